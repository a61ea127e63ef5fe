from sb3_po2pe.po2pe.po2pe import PO2PE
from sb3_po2pe.po2pe.policies import LinearPolicy, MlpPolicy

__all__ = ["PO2PE", "LinearPolicy", "MlpPolicy"]
