"""Floor 3: the paper's experiments (packing, ...), one command each.

    python -m tangle_gym.experiments.packing --quick
    tangle-gym packing --quick

Each writes a CSV of raw per-replica results, a PNG shaped like the paper's panel and a
printed table of our fitted constants next to the paper's.  They use the world only
through :mod:`tangle_gym.world`.
"""
