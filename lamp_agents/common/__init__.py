"""Pieces every agent and the experiment share: atomic file writes, logdir locks, devices,
networks, episode videos and the ``--set`` settings parser."""
