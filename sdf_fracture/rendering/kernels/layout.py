"""The render kernel's configuration vector (shared with ``tracer.py``, which
fills it) and its limits."""

# cfg layout (shared with tracer.py)
C_EYE, C_FWD, C_RIGHT, C_UP = 0, 3, 6, 9
C_TAN, C_ASPECT, C_W, C_H, C_SIZE, C_GZ, C_GROUND, C_SHADOWS, C_AO = 12, 13, 14, 15, 16, 17, 18, 19, 20
C_LO, C_HI, C_SUN, C_INV_LF, C_INV_LP, C_NODES, C_SPP = 21, 24, 27, 30, 31, 32, 33
CFG_SIZE = 34
BIG = 1e30
MAX_CANDIDATES = 32
"""Pieces a primary ray may list (more: it walks the BVH at every step)."""
