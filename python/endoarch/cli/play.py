"""endoarch-play: record one navigation episode as a video, an animated GIF or a PNG.

    endoarch-play --seed 3 --policy expert --out run.gif
    endoarch-play --seed 3 --policy random --out run.png --arch-type I
    endoarch-play --seed 3 --policy runs/quick/best.pt --out run.mp4

--policy: ``random`` (uniform actions), ``expert`` (the privileged scripted controller),
``lookahead`` (it with manoeuvres tried on the simulation where it gets stuck) or the path
of a training checkpoint / run directory (``endoarch.rl.load_policy``, deterministic).
Frames are the env's fluoroscopy-style ``rgb_array`` renders. ``.gif`` is written with Pillow,
``.mp4`` with matplotlib's ffmpeg writer (needs ffmpeg on PATH), ``.png`` is the final frame
with the tip's trajectory drawn over it and a strip of frames along the episode.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

FORMATS = (".gif", ".mp4", ".png")


class PlayError(RuntimeError):
    """A clear, user-facing failure (bad policy, missing ffmpeg, ...)."""


# --------------------------------------------------------------------------- policies

class _RandomPolicy:
    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)

    def reset(self, env):
        pass

    def act(self, env, obs):
        return self.rng.uniform(-1.0, 1.0, 2).astype(np.float32)


class _ExpertPolicy:
    def __init__(self, name: str = "ExpertController"):
        from endoarch import control
        self.ctrl = getattr(control, name)()

    def reset(self, env):
        self.ctrl.reset(env)

    def act(self, env, obs):
        return self.ctrl.act(env)


class _CheckpointPolicy:
    def __init__(self, path: str):
        if not os.path.exists(path):
            raise PlayError(f"--policy {path!r}: not 'random', 'expert', 'lookahead' or an existing checkpoint path")
        try:
            from endoarch.rl import load_policy  # provided by the training package, imported lazily
        except ImportError as e:
            raise PlayError(f"--policy {path!r}: loading checkpoints needs endoarch.rl.load_policy, "
                            f"which is not available ({e}); use --policy random or expert") from None
        try:
            self.policy = load_policy(path)
        except Exception as e:  # a corrupt or foreign file: say which
            raise PlayError(f"--policy {path!r}: could not load the checkpoint ({type(e).__name__}: {e})") from None

    def reset(self, env):
        self.policy.reset()

    def act(self, env, obs):
        return self.policy.act(obs)


def make_policy(name: str, seed: int):
    if name == "random":
        return _RandomPolicy(seed)
    if name == "expert":
        return _ExpertPolicy()
    if name == "lookahead":
        return _ExpertPolicy("LookaheadExpert")
    return _CheckpointPolicy(name)


# --------------------------------------------------------------------------- recording

def record(env, policy, seed: int, max_steps: int | None = None, options: dict | None = None) -> dict:
    """Run one episode; returns ``frames`` (list of (H, W, 3) uint8), ``tips`` ((T, 2) mm in the
    tracking frame), ``info`` (the last step's) and ``steps``."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed, options=options)
    policy.reset(env)
    frames = [env.render()]
    tips = [base._frame.project(base.sim.tip_position)]
    limit = base.max_episode_steps if max_steps is None else int(max_steps)
    steps = 0
    while steps < limit:
        obs, _, terminated, truncated, info = env.step(policy.act(env, obs))
        steps += 1
        frames.append(env.render())
        tips.append(base._frame.project(base.sim.tip_position))
        if terminated or truncated:
            break
    return {"frames": frames, "tips": np.asarray(tips), "info": info, "steps": steps}


def _write_gif(frames, path: str, fps: float) -> None:
    from PIL import Image
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000.0 / fps)),
                   loop=0, optimize=False)


def _write_mp4(frames, path: str, fps: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib import animation
    import matplotlib.pyplot as plt
    if not animation.writers.is_available("ffmpeg"):
        raise PlayError("writing .mp4 needs ffmpeg on PATH (matplotlib's ffmpeg writer), which is not "
                        "installed here; write a .gif instead (--out run.gif)")
    h, w = frames[0].shape[:2]
    dpi = 100
    fig = plt.figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_axis_off()
    im = ax.imshow(frames[0])
    writer = animation.FFMpegWriter(fps=fps)
    try:
        with writer.saving(fig, path, dpi):
            for f in frames:
                im.set_data(f)
                writer.grab_frame()
    finally:
        plt.close(fig)


def _write_png(env, result: dict, path: str, title: str, strip: int = 6) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    frames = result["frames"]
    renderer = env.unwrapped._renderer
    px = renderer.to_pixels(result["tips"])
    n = min(strip, len(frames))
    picks = np.unique(np.linspace(0, len(frames) - 1, n).round().astype(int))
    fig = plt.figure(figsize=(2.0 * len(picks), 2.0 * len(picks) * 0.5 + 4.5))
    gs = fig.add_gridspec(2, len(picks), height_ratios=[2.2, 1.0])
    ax = fig.add_subplot(gs[0, :])
    ax.imshow(frames[-1])
    ax.plot(px[:, 0], px[:, 1], "-", color="tab:blue", lw=1.2, alpha=0.9, label="tip trajectory")
    ax.plot(px[0, 0], px[0, 1], "o", color="tab:blue", ms=4)
    ax.set_axis_off()
    ax.set_title(title, fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    for k, i in enumerate(picks):
        a = fig.add_subplot(gs[1, k])
        a.imshow(frames[i])
        a.set_axis_off()
        a.set_title(f"step {i}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="endoarch-play", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="episode seed (geometry and target), default 0")
    p.add_argument("--policy", default="expert", help="random, expert, lookahead or a checkpoint path (default expert)")
    p.add_argument("--out", default="run.gif", help="output file: .gif, .mp4 or .png (default run.gif)")
    p.add_argument("--arch-type", nargs="+", default=None, metavar="TYPE",
                   help="arch type(s) to draw from (default: the paper's distribution)")
    p.add_argument("--arch-seeds", nargs="+", type=int, default=None, metavar="SEED",
                   help="arch seeds to draw from (default: all)")
    p.add_argument("--scale-one", action="store_true", help="width and height scale 1 (no scale variation)")
    p.add_argument("--evalset", default=None, help="play entry --index of this eval set instead")
    p.add_argument("--index", type=int, default=0, help="eval-set entry (with --evalset)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length (default 450, eval mode)")
    p.add_argument("--size", type=int, default=256, help="frame size in pixels (default 256)")
    p.add_argument("--fps", type=float, default=7.5, help="frames per second (default 7.5, real time)")
    p.add_argument("--cache-dir", default=None, help="mesh cache directory")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    ext = os.path.splitext(args.out)[1].lower()
    if ext not in FORMATS:
        print(f"endoarch-play: --out must end in {', '.join(FORMATS)}, got {args.out!r}", file=sys.stderr)
        return 2
    if args.max_steps is not None and args.max_steps < 1:
        print("endoarch-play: --max-steps must be >= 1", file=sys.stderr)
        return 2
    if args.fps <= 0 or args.size < 16:
        print("endoarch-play: --fps must be > 0 and --size >= 16", file=sys.stderr)
        return 2
    if ext == ".mp4":
        from matplotlib import animation
        if not animation.writers.is_available("ffmpeg"):
            print("endoarch-play: writing .mp4 needs ffmpeg on PATH (matplotlib's ffmpeg writer), which is "
                  "not installed here; write a .gif instead (--out run.gif)", file=sys.stderr)
            return 2
    from endoarch.envs import AorticArchNav
    kw = dict(render_mode="rgb_array", mode="eval", render_size=(args.size, args.size), cache_dir=args.cache_dir)
    if args.max_steps is not None:
        kw["max_episode_steps"] = args.max_steps
    if args.arch_type is not None:
        kw["arch_types"] = list(args.arch_type)
    if args.arch_seeds is not None:
        kw["seeds"] = list(args.arch_seeds)
    if args.scale_one:
        kw.update(width_scale=1.0, height_scale=1.0)
    if args.evalset is not None:
        kw["evalset"] = args.evalset
    try:
        policy = make_policy(args.policy, args.seed)
        env = AorticArchNav(**kw)
    except (PlayError, ValueError) as e:
        print(f"endoarch-play: {e}", file=sys.stderr)
        return 2
    options = {"evalset_index": args.index} if args.evalset is not None else None
    result = record(env, policy, args.seed, options=options)
    info = result["info"]
    outcome = "reached the target" if info["success"] else ("simulation failed" if info.get("sim_error") else "did not reach")
    title = (f"{info['geometry_id']}  target {info['target_branch']}  policy {os.path.basename(args.policy)}: "
             f"{outcome} in {result['steps']} steps (path left {info['path_length']:.0f} mm)")
    try:
        if ext == ".gif":
            _write_gif(result["frames"], args.out, args.fps)
        elif ext == ".mp4":
            _write_mp4(result["frames"], args.out, args.fps)
        else:
            _write_png(env, result, args.out, title)
    except PlayError as e:
        print(f"endoarch-play: {e}", file=sys.stderr)
        return 2
    finally:
        env.close()
    print(title)
    print(f"wrote {args.out} ({len(result['frames'])} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
