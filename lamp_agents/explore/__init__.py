"""Exploration terms: Plan2Explore's ensemble disagreement and RND, for the world-model agent
(RND also backs the SB3 agents' novelty, :mod:`lamp_agents.sb3.rnd`).

LAMP pretrains on a mix of a novelty term and the language reward,

    r = alpha * r_explore + (1 - alpha) * r_LAMP,    alpha = 0.9

(the paper's "Exploration Intrinsic Scale 0.9, Extrinsic Scale 0.1"). The two novelty terms
enter at different places:

- :class:`Plan2Explore` scores imagined steps: ``intrinsic_reward(feat, action)`` of each
  imagined latent and the action taken from it, mixed with the reward head's prediction of
  ``r_LAMP`` inside imagination (P2E's own reward normaliser has momentum 1.0, a no-op; the mix
  is then normalised like any actor reward). The ensemble trains on replayed posterior sequences
  (:meth:`Plan2Explore.update_from_sequence`).
- :class:`RND` scores real observations: the bonus of each replayed image, mixed with the
  batch's VLM reward, replaces the batch reward the reward head learns, so imagination sees
  novelty only through the reward head.
"""

from lamp_agents.explore.plan2explore import Disagreement, EnsembleLinear, Plan2Explore
from lamp_agents.explore.rnd import RND

__all__ = ["RND", "Disagreement", "EnsembleLinear", "Plan2Explore"]
