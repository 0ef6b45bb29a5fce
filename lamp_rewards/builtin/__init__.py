"""The built-in in-domain reward model's data generation, training and evaluation.

The model itself is :mod:`lamp_rewards.models.builtin`; these modules rebuild its shipped weights
(``lamp_rewards/assets/builtin/model.pt``) from the suite's own rendered demonstrations:
``python -m lamp_rewards.builtin.data``, then ``.train``, then ``.evaluate``.
"""
