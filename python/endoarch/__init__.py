"""endoarch: autonomous endovascular guidewire navigation.

Layers, in the order of the data flow, each importing only those before it (checked by the
import contract in pyproject.toml): anatomy (aortic arch generator, millimetres) -> sim (the
C++ beam FE guidewire core, SI inside, millimetres at its Python face) -> envs (the Gymnasium
task) -> control (scripted experts) -> rl (recurrent SAC) -> cli. See docs/architecture.md.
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
