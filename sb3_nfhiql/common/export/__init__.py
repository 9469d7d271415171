"""The torch-free half of the package: the NumPy runtime that runs an exported policy and the hierarchical control
loop it shares with the PyTorch policy. Nothing here imports torch, gymnasium or SB3, directly or not: a deployment
board runs these modules alone."""
