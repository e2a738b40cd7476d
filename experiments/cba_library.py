"""Dissertation Table 1: the UFV library's second floor (11 x 11 cells), Q-learning with the CBA 2022
schedule and rewards (Algorithm 1, eq. 2.2) against the greedy baselines and the exact optimum.

Run: ``python -m experiments.cba_library [--seeds N] [--simulate] [--out DIR]`` (``--help`` for all options).
"""

from experiments.grid_study import main

if __name__ == "__main__":
    main(map_name="cba_library", schedule="cba2022", reward="cba2022")
