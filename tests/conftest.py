import os

# Rendering tests draw off-screen through EGL (MuJoCo picks its back end at import).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN", "off")
