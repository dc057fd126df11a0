"""Evaluation and training figures (small PNGs, matplotlib Agg, never shown), read from saved results only.

Each plotting function takes arrays or dicts, writes one PNG and returns its path;
`make_figures(OUT)` draws them all from what uavjax.evaluate saved in OUT (evaluation.json,
traces/<scenario>.npz, surfaces/<label>.npz). No pyplot: figures are plain Figure objects, so
nothing touches a global backend or opens a window.
"""

from __future__ import annotations

import json
import pathlib

import numpy as np
from matplotlib.figure import Figure

from uavjax.evaluation.tracking_metrics import count_failed

FIGSIZE_IN, DPI = (6.0, 4.5), 100  # 600 x 450 pixels
EPISODE = 0  # the episode drawn in the time-response and path figures
TARGET_STYLE = {"color": "k", "ls": "--", "lw": 1.2, "label": "target"}


def _save(figure: Figure, path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    return path


def _colours(names) -> dict[str, str]:
    """RL agents in the tab10 colours, PDs in greys/red so that they read as baselines."""
    pd_colours = iter(("tab:red", "tab:gray", "tab:brown", "tab:olive", "black", "silver", "darkred", "goldenrod") * 4)
    rl_colours = iter(("tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:cyan", "tab:pink") * 4)
    return {n: next(pd_colours) if n.startswith("PD") else next(rl_colours) for n in names}


def error_boxplots(path, axis_errors: dict[str, np.ndarray], title: str) -> pathlib.Path:
    """Boxplots of |error| in y and in z per controller; axis_errors[name] is (..., 2) over all steps."""
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    names = list(axis_errors)
    colours = _colours(names)
    for index, axis_name in enumerate(("y", "z")):
        axis = figure.add_subplot(1, 2, index + 1)
        data = [np.asarray(axis_errors[n])[..., index].ravel() for n in names]
        boxes = axis.boxplot(data, showfliers=False, showmeans=True, patch_artist=True, widths=0.6,
                             meanprops={"marker": "^", "markerfacecolor": "w", "markeredgecolor": "k", "markersize": 5})
        for patch, name in zip(boxes["boxes"], names):
            patch.set_facecolor(colours[name])
            patch.set_alpha(0.6)
        axis.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
        axis.set_ylabel(f"|error| in {axis_name} (normalized image units)", fontsize=8)
        axis.set_title(f"{axis_name} axis", fontsize=9)
        axis.grid(axis="y", alpha=0.3)
    figure.suptitle(f"{title}\n(boxes: quartiles; whiskers: 1.5 IQR; triangle: mean; outliers hidden)", fontsize=8)
    return _save(figure, path)


def time_response(path, time_s: np.ndarray, target_yz_m: np.ndarray, uav_yz_m: dict[str, np.ndarray],
                  title: str) -> pathlib.Path:
    """Target and UAV y(t) and z(t) of one episode; uav_yz_m[name] is (T, 2), NaN after a failure."""
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    colours = _colours(uav_yz_m)
    for index, axis_name in enumerate(("y", "z")):
        axis = figure.add_subplot(2, 1, index + 1)
        axis.plot(time_s, target_yz_m[:, index], **TARGET_STYLE)
        for name, yz in uav_yz_m.items():
            axis.plot(time_s, yz[:, index], color=colours[name], lw=1.2, label=name)
        axis.set_ylabel(f"{axis_name} (m)")
        axis.grid(alpha=0.3)
        if index == 0:
            axis.set_title(title, fontsize=9)
            axis.legend(fontsize=7, loc="best")
    axis.set_xlabel("time (s)")
    return _save(figure, path)


def yz_path(path, target_yz_m: np.ndarray, uav_yz_m: dict[str, np.ndarray], title: str) -> pathlib.Path:
    """The target's and the UAVs' paths in the YZ plane for one episode (start marked by a circle)."""
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    axis = figure.add_subplot(1, 1, 1)
    colours = _colours(uav_yz_m)
    axis.plot(target_yz_m[:, 0], target_yz_m[:, 1], **TARGET_STYLE)
    axis.plot(*target_yz_m[0], "ko", ms=5)
    for name, yz in uav_yz_m.items():
        axis.plot(yz[:, 0], yz[:, 1], color=colours[name], lw=1.2, label=name)
        axis.plot(*yz[0], "o", color=colours[name], ms=5)
    axis.set_xlabel("y (m)")
    axis.set_ylabel("z (m)")
    axis.set_aspect("equal", adjustable="datalim")
    axis.grid(alpha=0.3)
    axis.legend(fontsize=7, loc="best")
    axis.set_title(title, fontsize=9)
    return _save(figure, path)


def _heatmap(axis, offsets_y, offsets_z, values, title: str):
    extent = (offsets_y[0], offsets_y[-1], offsets_z[0], offsets_z[-1])
    image = axis.imshow(values, origin="lower", extent=extent, cmap="coolwarm", vmin=-1, vmax=1, aspect="auto")
    axis.contour(offsets_y, offsets_z, values, levels=[-0.5, 0.0, 0.5], colors="k", linewidths=0.6)
    axis.set_title(title, fontsize=8)
    return image


def policy_surface(path, offsets_y: np.ndarray, offsets_z: np.ndarray, actions: np.ndarray, title: str) -> pathlib.Path:
    """Heatmaps of the actor's y and z commands (actions (Gz, Gy, 2)) over the image-offset grid."""
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    for index, axis_name in enumerate(("y", "z")):
        axis = figure.add_subplot(1, 2, index + 1)
        image = _heatmap(axis, offsets_y, offsets_z, actions[..., index], f"{axis_name} command")
        axis.set_xlabel("image offset y")
        if index == 0:
            axis.set_ylabel("image offset z")
    figure.colorbar(image, ax=figure.axes, orientation="horizontal", shrink=0.7, label="action (x max speed)")
    figure.suptitle(title, fontsize=8)
    return _save(figure, path)


def policy_evolution(path, offsets_y: np.ndarray, offsets_z: np.ndarray, actions: np.ndarray,
                     agent_titles: list[str], title: str) -> pathlib.Path:
    """Small multiples of the y command (actions (K, Gz, Gy, 2)) of K pool agents, first to last."""
    count = len(actions)
    columns = min(3, count)
    rows = int(np.ceil(count / columns))
    figure = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    for index in range(count):
        axis = figure.add_subplot(rows, columns, index + 1)
        image = _heatmap(axis, offsets_y, offsets_z, actions[index, ..., 0], agent_titles[index])
        axis.set_xticks([-1, 0, 1])
        axis.set_yticks([-1, 0, 1])
        axis.tick_params(labelsize=6)
    figure.colorbar(image, ax=figure.axes, shrink=0.8, label="y command (x max speed)")
    figure.suptitle(f"{title}\n(x: image offset y, y: image offset z)", fontsize=8)
    return _save(figure, path)


def _episode(data, index: int, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """(target (T, 2), UAV (T, 2) with NaN after the episode ended) of one controller's episode."""
    alive = data["alive"][index, :, episode] > 0
    uav = np.where(alive[:, None], data["uav_yz_m"][index, :, episode], np.nan)
    return data["target_yz_m"][index, :, episode], uav


def make_figures(out_dir) -> list[pathlib.Path]:
    """Draws every evaluation figure from OUT/evaluation.json and the saved traces and surfaces."""
    out_dir = pathlib.Path(out_dir)
    evaluation = json.loads((out_dir / "evaluation.json").read_text())
    rl_names = evaluation["rl_controllers"]
    tuned = list(dict.fromkeys(r["pd_tuned"] for r in evaluation["runs"]))
    paths = []
    for scenario in evaluation["scenarios"]:
        with np.load(out_dir / evaluation["traces"][scenario]) as data:
            data = {k: data[k] for k in data.files}
        names = [str(n) for n in data["controllers"]]
        errors = count_failed(np.abs(data["image_offset"]), data["alive"])
        paths.append(error_boxplots(out_dir / f"boxplot_{scenario}.png", dict(zip(names, errors)),
                                    f"{scenario}: |image error| over {evaluation['episodes']} episodes"))
        shown = [n for n in names if n in rl_names or n in tuned]
        episodes = {n: _episode(data, names.index(n), EPISODE) for n in shown}
        target = episodes[shown[0]][0]
        uav = {n: e[1] for n, e in episodes.items()}
        time_s = (np.arange(len(target)) + 1) * float(data["dt_s"])
        paths.append(time_response(out_dir / f"time_response_{scenario}.png", time_s, target, uav,
                                   f"{scenario}: episode {EPISODE}, target vs UAV"))
        paths.append(yz_path(out_dir / f"path_{scenario}.png", target, uav, f"{scenario}: episode {EPISODE}, YZ plane"))
    for surface in evaluation["surfaces"]:
        with np.load(out_dir / surface["file"]) as data:
            data = {k: data[k] for k in data.files}
        stem, label = surface["stem"], surface["label"]
        paths.append(policy_surface(out_dir / f"policy_surface_{stem}.png", data["offsets_y"], data["offsets_z"],
                                    data["chosen_actions"], f"{label}: chosen agent {int(data['chosen'])}, "
                                                            "other inputs 0 (in view)"))
        titles = [f"agent {a} (epoch {e})" for a, e in zip(data["pool_agents"], data["pool_epochs"])]
        paths.append(policy_evolution(out_dir / f"policy_evolution_{stem}.png", data["offsets_y"], data["offsets_z"],
                                      data["pool_actions"], titles, f"{label}: y command across the pool"))
    return paths


TRAINING_PANELS = (
    ("tracking", ("image_error", "position_error_m")),
    ("reward per step", ("reward",)),  # and every reward/<term>
    ("TD3 losses", ("td3/critic_loss", "td3/actor_loss")),
    ("exploration and outcomes", ("explore/pd_fraction", "in_view", "held", "lost", "out_of_bounds")),
)


def training_curves(path, records: list[dict], title: str) -> pathlib.Path:
    """Per-epoch training metrics (metrics.jsonl records) against env steps, stage starts marked."""
    figure = Figure(figsize=(8.0, 6.0), dpi=DPI, layout="constrained")
    steps = np.asarray([r["env_steps"] for r in records], np.float64)
    stage_starts = [i for i in range(1, len(records)) if records[i]["stage"] != records[i - 1]["stage"]]
    for index, (panel, names) in enumerate(TRAINING_PANELS):
        axis = figure.add_subplot(2, 2, index + 1)
        terms = tuple(sorted(k for k in records[0] if k.startswith("reward/"))) if names == ("reward",) else ()
        for name in names + terms:
            if name in records[0]:
                axis.plot(steps, [r.get(name, np.nan) for r in records], lw=1.1, label=name)
        for start in stage_starts:
            axis.axvline(steps[start], color="k", ls=":", lw=0.8)
        axis.set_title(panel, fontsize=9)
        axis.set_xlabel("env steps", fontsize=8)
        axis.tick_params(labelsize=7)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=6, loc="best")
    figure.suptitle(f"{title}\n(dotted lines: stage starts)", fontsize=9)
    return _save(figure, path)
