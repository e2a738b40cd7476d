"""Lifelong warehouse fleets: problems, the simulator that owns the rules, and the throughput bound.

`problem` (the `Problem` every reader returns), `league` (the League of Robot Runners' files, read
as their start kit reads them, and written back), `problems` (named problems: the League's shipped
ones, the two-floor library, seeded warehouses), `lifelong` (the simulator: clock, task reveal and
assignment, time limit, validation, livelocks), `bound` (each robot alone, no congestion),
`planners` (the methods by name; prioritized planning and CBS as rolling planners), `lifts` (the
two-floor library's channels as lift cars in the simulator, section 4.3), `league_peer`
(our planner inside the League's start kit, and its runs replayed through ours). Data flows one way:
problem -> graph -> planner -> validated steps -> metrics.
"""
