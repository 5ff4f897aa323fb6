"""The shading constants shared by the Taichi renderer and the GLSL shader.

Both read these numbers, so the two images agree pixel for pixel up to
float rounding (tested by PSNR).  Colours are linear RGB; the output is
gamma 2.2.
"""

SUN = (0.55, -0.35, 0.76)
"""Direction towards the sun (normalised by the renderers)."""
SUN_COLOR = (0.92, 0.85, 0.74)
SKY_ZENITH = (0.30, 0.46, 0.74)
SKY_HORIZON = (0.80, 0.85, 0.91)
SKY_AMBIENT = (0.30, 0.36, 0.46)
INTERIOR = (0.86, 0.76, 0.62)
"""Cut faces: freshly exposed material, matte (no specular)."""
GROUND_A = (0.56, 0.55, 0.53)
GROUND_B = (0.46, 0.45, 0.44)
GROUND_TILE = 0.25
"""Checker tile size, in units of the scene size."""
SPECULAR = 0.22
SHININESS = 40.0
SHADOW_K = 12.0
"""Penumbra sharpness of the soft shadows (larger: harder)."""
AO_STEP = 0.012
"""AO tap spacing along the normal, in units of the scene size."""
AO_TAPS = 4
AO_STRENGTH = 1.8
AO_FLOOR = 0.3
"""Ambient light never drops below this share (creases stay readable)."""
FOG = 5.0
"""Ground fades into the sky over this many scene sizes."""
MAX_STEPS = 160
SHADOW_STEPS = 32
SHADOW_MIN_STEP = 0.006
"""Smallest soft-shadow step, in units of the scene size."""
PENUMBRA = 0.03
"""Widest penumbra drawn, in units of the scene size: shadow rays consider pieces this close."""
GAMMA = 1.0 / 2.2
