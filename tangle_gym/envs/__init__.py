"""Floor 3: the Gymnasium environments (registered on ``import tangle_gym``)."""
from .base import ACTION_NAMES
from .bin_pick_v0 import TangleBinPickEnv
from .pick_v0 import TanglePickEnv
from .quota_v0 import TanglePickQuotaEnv
from .video import save_video

__all__ = ["ACTION_NAMES", "TanglePickEnv", "TangleBinPickEnv", "TanglePickQuotaEnv", "save_video"]
