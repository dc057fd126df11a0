"""One evaluation episode as a GIF: RL and PD side by side.

Where an OpenGL backend works (MUJOCO_GL=egl or osmesa), MuJoCo's offscreen renderer draws the
scene from the 'chase' camera, the UAV and the target placed from the saved Trace (the Trace holds
the UAV's y, z only: it is drawn level at x = 0, the standoff the flight stack holds). Rendering
runs in a child process per backend, because MuJoCo picks its GL backend when it is imported and
a broken GL driver can kill a process; any failure there falls back, with a one-line notice, to a
matplotlib animation of the same episode in the YZ plane (matplotlib's PillowWriter). A missing
renderer never raises.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

GL_BACKENDS = ("egl", "osmesa")
FRAME_HEIGHT, FRAME_WIDTH = 240, 320  # per side
CAMERA = "chase"
TARGET_BODY = "target"


def episode_arrays(traces: dict, names: tuple[str, ...], episode: int = 0) -> dict[str, np.ndarray]:
    """Target (T, 2) and each named controller's UAV (T, 2), held at its last position after failing."""
    controllers = [str(n) for n in traces["controllers"]]
    out = {"target_yz_m": np.asarray(traces["target_yz_m"][controllers.index(names[0]), :, episode])}
    for name in names:
        index = controllers.index(name)
        uav = np.asarray(traces["uav_yz_m"][index, :, episode], np.float64)
        alive = np.asarray(traces["alive"][index, :, episode]) > 0
        last = np.maximum.accumulate(np.where(alive, np.arange(len(alive)), 0))
        out[name] = uav[last]
    return out


def _write_gif(path: pathlib.Path, frames: list[np.ndarray], dt_s: float) -> None:
    """Writes RGB frames as a looping GIF (imageio if installed, else Pillow)."""
    try:
        import imageio.v3 as iio

        iio.imwrite(path, np.stack(frames), duration=1000 * dt_s, loop=0)
    except ImportError:
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 * dt_s)), loop=0)


def _render_worker(model_file: str, frames_file: str, gif_file: str) -> None:
    """Child process: renders the saved episode with mujoco.Renderer into a GIF."""
    import mujoco
    from PIL import Image, ImageDraw

    model = mujoco.MjModel.from_binary_path(model_file)
    with np.load(frames_file) as saved:
        qpos, mocap, labels, dt_s = saved["qpos"], saved["mocap_pos"], saved["labels"], float(saved["dt_s"])
    target = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, TARGET_BODY)])
    renderer = mujoco.Renderer(model, FRAME_HEIGHT, FRAME_WIDTH)
    datas = [mujoco.MjData(model) for _ in labels]
    frames = []
    for step in range(qpos.shape[1]):
        sides = []
        for side, (data, label) in enumerate(zip(datas, labels)):
            data.qpos[:] = qpos[side, step]
            data.mocap_pos[target] = mocap[step]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=CAMERA)
            image = Image.fromarray(renderer.render())
            ImageDraw.Draw(image).text((6, 4), f"{label}  t={(step + 1) * dt_s:.2f} s", fill=(255, 255, 255))
            sides.append(np.asarray(image))
        frames.append(np.concatenate(sides, axis=1))
    renderer.close()
    _write_gif(pathlib.Path(gif_file), frames, dt_s)


def render_mujoco(path, arrays: dict, names, standoff_m: float, dt_s: float, model) -> tuple[bool, str]:
    """Tries each GL backend in a child process; (True, backend) on success, else (False, reasons)."""
    import mujoco

    path = pathlib.Path(path)
    target = arrays["target_yz_m"]
    qpos = np.zeros((len(names), len(target), 7))
    qpos[..., 3] = 1.0
    for side, name in enumerate(names):
        qpos[side, :, 1:3] = arrays[name]
    mocap = np.concatenate([np.full((len(target), 1), standoff_m), target], axis=1)
    configured = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = list(dict.fromkeys(([configured] if configured else []) + list(GL_BACKENDS)))
    reasons = []
    with tempfile.TemporaryDirectory() as folder:
        model_file, frames_file = os.path.join(folder, "model.mjb"), os.path.join(folder, "frames.npz")
        mujoco.mj_saveModel(model, model_file, None)
        np.savez(frames_file, qpos=qpos, mocap_pos=mocap, labels=np.asarray(names), dt_s=dt_s)
        for backend in backends:
            importable = str(pathlib.Path(__file__).resolve().parents[2])  # the folder holding the uavjax package
            env = {**os.environ, "MUJOCO_GL": backend,
                   "PYTHONPATH": os.pathsep.join(filter(None, [importable, os.environ.get("PYTHONPATH")]))}
            if backend in GL_BACKENDS:
                env["PYOPENGL_PLATFORM"] = backend
            command = [sys.executable, "-c", "import sys; from uavjax.reporting.video import _render_worker; "
                       "_render_worker(*sys.argv[1:])", model_file, frames_file, str(path.resolve())]
            try:
                done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120 + len(target),
                                      cwd=folder)
            except (OSError, subprocess.SubprocessError) as error:
                reasons.append(f"{backend}: {type(error).__name__}")
                continue
            if done.returncode == 0 and path.is_file() and path.stat().st_size > 0:
                return True, backend
            tail = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
            reasons.append(f"{backend}: {tail[:120]}")
    return False, "; ".join(reasons)


def render_matplotlib(path, arrays: dict, names, dt_s: float, title: str = "") -> pathlib.Path:
    """The episode as a matplotlib animation in the YZ plane (target and the UAVs), saved by PillowWriter."""
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = pathlib.Path(path)
    target = arrays["target_yz_m"]
    figure = Figure(figsize=(4.8, 3.6), dpi=100, layout="constrained")
    FigureCanvasAgg(figure)
    axis = figure.add_subplot(1, 1, 1)
    every = np.concatenate([target] + [arrays[n] for n in names])
    low, high = every.min(axis=0) - 0.15, every.max(axis=0) + 0.15
    axis.set_xlim(low[0], high[0])
    axis.set_ylim(low[1], high[1])
    axis.set_aspect("equal", adjustable="box")
    axis.set_xlabel("y (m)")
    axis.set_ylabel("z (m)")
    axis.grid(alpha=0.3)
    target_trail, = axis.plot([], [], "k--", lw=0.8)
    target_dot, = axis.plot([], [], "o", color="gold", mec="k", ms=9, label="target")
    colours = ("tab:blue", "tab:red", "tab:green", "tab:purple")
    trails, dots = [], []
    for name, colour in zip(names, colours):
        trails.append(axis.plot([], [], color=colour, lw=1.0)[0])
        dots.append(axis.plot([], [], "s", color=colour, ms=7, label=name)[0])
    axis.legend(fontsize=7, loc="upper right")
    clock = axis.set_title(title, fontsize=8)
    writer = PillowWriter(fps=max(1, int(round(1.0 / dt_s))))
    with writer.saving(figure, str(path), dpi=100):
        for step in range(len(target)):
            target_trail.set_data(target[: step + 1, 0], target[: step + 1, 1])
            target_dot.set_data([target[step, 0]], [target[step, 1]])
            for name, trail, dot in zip(names, trails, dots):
                trail.set_data(arrays[name][: step + 1, 0], arrays[name][: step + 1, 1])
                dot.set_data([arrays[name][step, 0]], [arrays[name][step, 1]])
            clock.set_text(f"{title}  t={(step + 1) * dt_s:.2f} s")
            writer.grab_frame()
    return path


def render_episode(path, traces: dict, names: tuple[str, str], standoff_m: float, model=None, episode: int = 0,
                   renderer: str = "auto") -> tuple[pathlib.Path, str]:
    """Writes one episode of two controllers as a GIF; returns (path, 'mujoco-<backend>' or 'matplotlib')."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = episode_arrays(traces, tuple(names), episode)
    dt_s = float(traces["dt_s"])
    if renderer not in ("auto", "matplotlib"):
        raise ValueError(f"renderer must be 'auto' or 'matplotlib', got {renderer!r}")
    reason = "matplotlib requested"
    if renderer == "auto" and model is not None:
        try:
            ok, detail = render_mujoco(path, arrays, names, standoff_m, dt_s, model)
        except Exception as error:  # noqa: BLE001 -- any renderer failure falls back
            ok, detail = False, f"{type(error).__name__}: {str(error)[:120]}"
        if ok:
            return path, f"mujoco-{detail}"
        reason = f"no working GL backend for MuJoCo rendering ({detail})"
    elif model is None:
        reason = "no MuJoCo model given"
    if renderer == "auto":
        print(f"video: {reason}; writing a matplotlib animation of the YZ plane instead")
    render_matplotlib(path, arrays, names, dt_s, f"{names[0]} vs {names[1]}, episode {episode}")
    return path, "matplotlib"
