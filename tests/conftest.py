import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# One compute thread per process, for the suite and the CLI processes it starts: its xdist
# workers and their subprocesses share the cores, and contended OpenMP threads spin-wait.
# Set before anything imports torch.
os.environ["OMP_NUM_THREADS"] = "1"
