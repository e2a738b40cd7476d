"""Multi-agent path finding for large fleets: one algorithm a file over one graph type.

`graph` holds the `Graph` (a grid of cells in the League of Robot Runners' row-major numbering, or
plain adjacency), its compiled breadth-first distances and their cache; the planners (`pibt`,
`lacam`, and the prioritized planner and CBS) plan over it with the "grid4" or "rotation" action
model. Data flows one way: graph -> distances -> planner -> positions (and headings) per step.
"""
