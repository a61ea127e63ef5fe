import os

from sb3_po2pe import envs  # noqa: F401  (registers the thesis's tasks with Gymnasium)
from sb3_po2pe.common.env_util import make_vec_env
from sb3_po2pe.po2pe import PO2PE

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["PO2PE", "__version__", "make_vec_env"]
