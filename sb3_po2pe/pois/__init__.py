from sb3_po2pe.pois.pois import POIS
from sb3_po2pe.pois.policies import LinearPolicy, MlpPolicy

__all__ = ["POIS", "LinearPolicy", "MlpPolicy"]
