"""Policies of POIS: Gaussian, with a linear (the thesis's) or MLP mean and a fixed or learnable std."""

from sb3_po2pe.common.policies import GaussianPolicy, LinearPolicy, MlpPolicy

__all__ = ["GaussianPolicy", "LinearPolicy", "MlpPolicy"]
