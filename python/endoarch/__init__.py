"""endoarch: autonomous endovascular guidewire navigation.

Layers (data flow): anatomy (aortic arch generator, millimetres) -> sim (C++ beam FEM
guidewire core, SI units inside, exposed in SI) -> envs -> rl.
"""

__version__ = "0.1.0"


def _register_environments() -> None:
    # Registration by entry-point string: `gymnasium.make("endoarch/AorticArchNav-v0")` works after
    # `import endoarch` without importing the simulator or the anatomy until an env is made.
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency; tolerate its absence for the core alone
        return
    if "endoarch/AorticArchNav-v0" not in gymnasium.registry:
        gymnasium.register(id="endoarch/AorticArchNav-v0", entry_point="endoarch.envs.aortic_arch_nav:AorticArchNav")


_register_environments()
