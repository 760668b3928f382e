"""``mecanum-render``: a real-time GIF or MP4 of a scripted controller tracking a reference.

Examples::

    mecanum-render --policy ipdsmc --reference circle                 # runs/render/ipdsmc_circle_ideal.gif
    mecanum-render --policy smc --preset disturbed --duration 10 --out runs/render/smc.mp4
    mecanum-render --policy ipd --reference figure_eight --fps 20 --speed 4   # 4× faster than real time

The env steps at 1/dt (1 kHz by default) and renders one frame per control period; the clip keeps
every ``1/(fps·dt)``-th frame, so that at ``--speed 1`` one second of clip is one simulated second.
GIFs need Pillow (the ``plot`` extra); MP4s need an FFmpeg encoder (``imageio-ffmpeg``, also in the
``plot`` extra). The output path is checked before simulating; the file is written atomically.
"""

from __future__ import annotations

import io
import math
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

import mecanum_env
from mecanum_env import ENV_ID
from mecanum_env.optional import try_import
from mecanum_env.env import MIN_DT, episode_steps
from mecanum_env.references import REFERENCES

from .cli_kit import Parser, number, path, usage_errors, write_errors
from .io import atomic_write_bytes, check_writable_dir
from .controller_registry import controller_names
from .policies import make_policy

with try_import("Pillow", extra="plot") as _pil:
    from PIL import Image

with try_import("imageio and imageio-ffmpeg", extra="plot") as _ffmpeg:
    import imageio.v2 as imageio
    import imageio_ffmpeg  # noqa: F401  (the encoder imageio writes MP4 with)

__all__ = ["DEFAULT_DIR", "FORMATS", "clip_stride", "main", "render_clip", "renderable_controllers"]

#: Where clips go by default (git-ignored).
DEFAULT_DIR = Path("runs") / "render"
#: Output formats by file suffix.
FORMATS = (".gif", ".mp4")


def clip_stride(*, fps: float, speed: float, dt: float, suffix: str) -> int:
    """Control steps between two frames of the clip: ``speed/(fps·dt)``, checked to be a whole number.

    Raises:
        ValueError: One line naming ``--fps``/``--speed`` when the frame period is not a whole number of
            control steps, or a GIF frame is not a whole number of 10 ms (GIF's time unit; 50 fps at most).
    """
    if not (math.isfinite(fps) and 0 < fps <= 100):
        raise ValueError(f"--fps must be in (0, 100] frames/s, got {fps}")
    if not (math.isfinite(speed) and 0 < speed <= 100):
        raise ValueError(f"--speed must be in (0, 100], got {speed}")
    if suffix == ".gif":
        centis = 100.0 / fps
        if fps > 50 or abs(centis - round(centis)) > 1e-9:
            raise ValueError(f"--fps {fps} cannot be timed exactly in a GIF (frames of whole 10 ms, at most 50 fps): "
                             "use 10, 20, 25 or 50, or an .mp4")
    stride = speed / (fps * dt)
    if abs(stride - round(stride)) > 1e-6 * max(1.0, stride) or round(stride) < 1:
        raise ValueError(f"--speed/--fps = {speed}/{fps} s per frame must be a whole number of control periods "
                         f"(dt = {dt} s)")
    return round(stride)


def _check_out(out: Path) -> Path:
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"--out must end in one of {list(FORMATS)}, got {str(out)!r}")
    if out.is_dir():
        raise ValueError(f"--out must be a file, got the folder {str(out)!r}")
    (_pil if suffix == ".gif" else _ffmpeg).check()
    check_writable_dir(out.parent, name="--out")
    return out


def renderable_controllers() -> tuple[str, ...]:
    """The registered controllers a clip can show: all but those that need the episode's true plant."""
    return controller_names(lambda spec: not spec.true_model)


def render_clip(policy: str, out: str | Path, *, reference: str = "circle", preset: str = "ideal",
                duration: float = 20.0, fps: float = 25.0, speed: float = 1.0, seed: int = 0,
                dt: float = 1e-3) -> dict[str, float]:
    """Simulate ``policy`` (paper gains) on one episode and write every frame it shows to ``out``.

    Args:
        policy: One of :func:`renderable_controllers`.
        out: ``.gif`` or ``.mp4`` file (parent folders are created).
        reference: The reference trajectory (``circle``, ``step``, ``figure_eight``, ...).
        preset: The env's preset.
        duration: Simulated time [s].
        fps: Frames per second of the clip.
        speed: Simulated seconds per clip second (1: real time).
        seed: The episode's seed.
        dt: Control period [s].

    Returns:
        ``frames``, ``clip_seconds``, ``sim_seconds``, ``rmse_position`` [m] of what was shown.

    Raises:
        ValueError: A bad argument (checked before simulating).
    """
    out = _check_out(Path(out))
    if policy not in renderable_controllers():
        raise ValueError(f"--policy must be one of {list(renderable_controllers())}, got {policy!r}")
    if reference not in REFERENCES:
        raise ValueError(f"--reference must be one of {sorted(REFERENCES)}, got {reference!r}")
    if preset not in mecanum_env.PRESETS:
        raise ValueError(f"--preset must be one of {list(mecanum_env.PRESETS)}, got {preset!r}")
    if not (math.isfinite(duration) and 0 < duration <= 600):
        raise ValueError(f"--duration must be in (0, 600] s, got {duration}")
    if not (math.isfinite(dt) and MIN_DT <= dt <= 0.1):  # 0 divided by zero below, nan was misnamed
        raise ValueError(f"--dt must be a control period in [{MIN_DT:g}, 0.1] s, got {dt}")
    stride = clip_stride(fps=fps, speed=speed, dt=dt, suffix=out.suffix.lower())
    env = gym.make(ENV_ID, preset=preset, reference=reference, duration=duration, dt=dt,
                   render_mode="rgb_array", max_episode_steps=episode_steps(duration, dt))
    ctrl = make_policy(policy, dt=dt, max_torque=float(env.unwrapped.max_torque))
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    sq_err, n, start = 0.0, 0, True
    done = False
    k = 0
    while not done:
        action, _ = ctrl.predict(obs, episode_start=np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        sq_err += float(info["error"][0] ** 2 + info["error"][1] ** 2)
        n += 1
        k += 1
        done = terminated or truncated
        if k % stride == 0 or done:
            frames.append(env.render())
    env.close()
    if out.suffix.lower() == ".gif":
        buf = io.BytesIO()
        imgs = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
        imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=round(1000 / fps),
                     loop=0, optimize=False)
        data = buf.getvalue()
    else:
        with tempfile.TemporaryDirectory() as tmp:  # FFmpeg writes to a file; the copy keeps the write atomic
            path = Path(tmp) / "clip.mp4"
            with imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=7,
                                    macro_block_size=8, pixelformat="yuv420p") as writer:
                for f in frames:
                    writer.append_data(f)
            data = path.read_bytes()
    atomic_write_bytes(out, data)
    return {"frames": float(len(frames)), "clip_seconds": (len(frames) - 1) / fps, "sim_seconds": k * dt,
            "rmse_position": math.sqrt(sq_err / max(n, 1))}


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-render``."""
    ap = Parser(prog="mecanum-render", description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default="ipdsmc", help=f"one of {list(renderable_controllers())} (paper gains)")
    ap.add_argument("--reference", default="circle", help=f"one of {sorted(REFERENCES)}")
    ap.add_argument("--preset", default="ideal", help=f"one of {list(mecanum_env.PRESETS)}")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--fps", type=float, default=25.0, help="clip frames per second")
    ap.add_argument("--speed", type=float, default=1.0, help="simulated seconds per clip second (1: real time)")
    ap.add_argument("--seed", type=number(int, 0, 2**32 - 1), default=0, help="episode seed")
    ap.add_argument("--dt", type=float, default=1e-3, help="control period [s]")
    ap.add_argument("--out", type=path, default=None,
                    help=f"output .gif or .mp4 (default: {DEFAULT_DIR}/<policy>_<reference>_<preset>.gif)")
    args = ap.parse_args(argv)
    out = args.out or DEFAULT_DIR / f"{args.policy}_{args.reference}_{args.preset}.gif"
    with write_errors(ap), usage_errors(ap):  # render_clip checks everything before it simulates
        try:  # an ImportError names the extra to install
            stats = render_clip(args.policy, out, reference=args.reference, preset=args.preset,
                                duration=args.duration, fps=args.fps, speed=args.speed, seed=args.seed, dt=args.dt)
        except ImportError as exc:
            raise ValueError(str(exc)) from None
    print(f"wrote {out}: {int(stats['frames'])} frames, {stats['clip_seconds']:.2f} s of clip for "
          f"{stats['sim_seconds']:.2f} s simulated, position RMSE {stats['rmse_position'] * 1000:.2f} mm",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
