"""endoarch: autonomous endovascular guidewire navigation.

Layers (data flow): anatomy (aortic arch generator, millimetres) -> sim (C++ beam FEM
guidewire core, SI units inside, exposed in SI) -> envs -> rl.
"""

__version__ = "0.1.0"
