"""V(s, g) of a trained NF-HIQL / HIQL at named points of pointmaze-medium, for task 3's goal, with the number of
steps it implies (``V = -(1 - gamma^n) / (1 - gamma)``, gamma 0.99).

    python benchmarks/experiments/value_at_points.py ALGO MODEL.zip

Task 3 starts in cell (5, 3) and ends in cell (4, 2): the two cells touch at one corner, between two walls, and
both real routes are 6 cells long (down-left through (6, 3), or up-right through (5, 4)). A value that ranks the
corner above the start cell's exits points the high level at a dead end. Cell (i, j) is centred at
x = 4 j - 4, y = 4 i - 4.
"""
import sys

import numpy as np
import torch as th

from sb3_nfhiql.algos import get_algo

th.set_num_threads(1)
GAMMA = 0.99
POINTS = {"start (task 3)": (8.32, 16.69), "corner, between walls": (6.67, 14.7), "exit down, cell (6,3)": (8, 20),
          "exit right, cell (5,4)": (12, 16), "route right, cell (4,4)": (12, 12), "route right, cell (3,3)": (8, 8),
          "route left, cell (6,1)": (0, 20), "route left, cell (4,1)": (0, 12), "goal": (3.31, 11.52)}
policy = get_algo(sys.argv[1]).load(sys.argv[2], device="cpu").policy
goal = th.tensor([POINTS["goal"]], dtype=th.float32)
with th.no_grad():
    for name, xy in POINTS.items():
        s = policy.scale_obs(th.tensor([xy], dtype=th.float32))
        v = policy.values(s, policy.goal_rep(s, policy.scale_goal(goal))).mean().item()
        steps = np.log1p(v * (1 - GAMMA)) / np.log(GAMMA) if -1 / (1 - GAMMA) < v < 0 else float("nan")
        print(f"{name:24s} V = {v:7.2f}   ~{steps:4.0f} steps")
