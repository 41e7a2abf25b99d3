"""The package's compiled parts: the localization's per-frame loops (localization/_kernels.c),
a follower's reference over its horizon (robot_agent/geometry/_kernels.c) and the simulated
camera's blur (drivers/sim/_camera_kernels.c).

Everything else is in pyproject.toml; setuptools reads both. A C compiler and Python's headers
are all they need (no numpy at build time: the modules take buffers).
"""

from setuptools import Extension, setup

# -fno-math-errno: lrint and the like inline (no libm call to set errno, which nothing reads).
FLAGS = ["-O3", "-fno-math-errno"]

setup(
    ext_modules=[
        Extension("localization._kernels", ["localization/_kernels.c"], extra_compile_args=FLAGS),
        Extension("robot_agent.geometry._kernels", ["robot_agent/geometry/_kernels.c"], extra_compile_args=FLAGS),
        Extension("drivers.sim._camera_kernels", ["drivers/sim/_camera_kernels.c"], extra_compile_args=FLAGS),
    ]
)
