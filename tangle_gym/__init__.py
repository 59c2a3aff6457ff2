"""tangle-gym: Gymnasium environments for entangled picking, simulated in MuJoCo.

Importing the package registers ``TanglePick-v0``, ``TangleBinPick-v0`` and
``TanglePickQuota-v0``.
"""
__version__ = "0.2.0"

from gymnasium.envs.registration import register, registry

for _id, _entry in (
    ("TanglePick-v0", "tangle_gym.envs.pick_v0:TanglePickEnv"),
    ("TangleBinPick-v0", "tangle_gym.envs.bin_pick_v0:TangleBinPickEnv"),
    ("TanglePickQuota-v0", "tangle_gym.envs.quota_v0:TanglePickQuotaEnv"),
):
    if _id not in registry:
        register(id=_id, entry_point=_entry)
