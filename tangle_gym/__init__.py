"""tangle-gym: Gymnasium environments for entangled picking, simulated in MuJoCo."""
__version__ = "0.1.0"
