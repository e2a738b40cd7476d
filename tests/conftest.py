import os

# Rendering tests need an off-screen OpenGL context; on a machine with no display that is EGL.
os.environ.setdefault("MUJOCO_GL", "egl")
