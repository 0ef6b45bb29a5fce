"""Pieces every agent and the experiment share: atomic file writes, logdir locks, devices,
networks, episode videos, the ``--set`` settings parser and the command line's argparse types."""
