"""Run by tests/test_multi_device.py in a subprocess with 4 fake CPU devices (the flag must precede jax).

    python tests/_multi_device_check.py OUT.json PART [PART ...]     PART: train, select, resume, sizes, refine

Writes one JSON object: per part, the largest differences between the 1- and 4-device results and
the device sets of the arrays, for the test to judge.
"""

from __future__ import annotations

import os
import sys

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json  # noqa: E402
import pathlib  # noqa: E402
import signal  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from uavjax.training import checkpoint as ckpt  # noqa: E402
from uavjax.training.rundir import read_metrics  # noqa: E402
from uavjax.evaluation import selection as select  # noqa: E402
from uavjax.training import sharding  # noqa: E402
from uavjax import train as train_module  # noqa: E402
from uavjax.training.compile_cache import enable_compilation_cache  # noqa: E402
from uavjax.config import override  # noqa: E402
from uavjax.presets import preset  # noqa: E402

GAINS = [4.0, 0.2]
COMPARED = ("image_error", "reward", "td3/critic_loss", "td3/actor_loss", "td3/q_mean", "env_steps", "updates",
            "explore/pd_fraction", "episodes_done")


def tiny_config(devices: int):
    """Preset tiny, fixed targets, 8 epochs of 4 envs x 10 steps; sizes divisible by 4."""
    return override(preset("tiny"), {"curriculum": {"training_type": "F"},
                                     "train": {"total_env_steps": 320, "checkpoint_every_epochs": 100,
                                               "devices": devices}})


def run_dir(root: pathlib.Path, name: str) -> pathlib.Path:
    """A run directory with the PD gains prewritten (no PD search)."""
    path = root / name
    path.mkdir(parents=True)
    ckpt.write_json(path / "pd.json", {"tuned_gains": GAINS})
    return path


def metrics(path: pathlib.Path) -> list[dict]:
    """metrics.jsonl as records."""
    return read_metrics(path)


def largest_difference(a: list[dict], b: list[dict]) -> dict:
    """Per metric, max |a - b| / (|a| + 1e-6) over epochs."""
    assert [r["epoch"] for r in a] == [r["epoch"] for r in b], "different epochs"
    return {name: max(abs(x[name] - y[name]) / (abs(x[name]) + 1e-6) for x, y in zip(a, b)) for name in COMPARED}


def record_layout(log: dict):
    """Wraps sharding.jit_trainer so that the device sets of the epoch's output state are recorded."""
    original = sharding.jit_trainer

    def wrapped(*args, **kwargs):
        compiled = original(*args, **kwargs)

        def epoch(state, stage):
            state, out = compiled.epoch(state, stage)
            log["env_obs"] = len(state.env_state.obs.sharding.device_set)
            log["env_obs_shard_rows"] = state.env_state.obs.addressable_shards[0].data.shape[0]
            log["buffer_obs"] = len(state.buffer.data.obs.sharding.device_set)
            log["buffer_obs_shard_rows"] = state.buffer.data.obs.addressable_shards[0].data.shape[0]
            log["actor_replicated"] = all(leaf.sharding.is_fully_replicated
                                          for leaf in jax.tree.leaves(state.td3.actor_params))
            return state, out

        return compiled._replace(epoch=epoch)

    sharding.jit_trainer = wrapped
    return original


def part_train(root: pathlib.Path) -> dict:
    """The same run on 1 and on 4 devices (train.train end to end)."""
    layouts = {}
    for devices in (1, 4):
        layouts[devices] = {}
        original = record_layout(layouts[devices])
        train_module.train(tiny_config(devices), run_dir(root, f"d{devices}"), progress=False, evaluate=False)
        sharding.jit_trainer = original
    return {"difference": largest_difference(metrics(root / "d1"), metrics(root / "d4")), "layout": layouts,
            "epochs": len(metrics(root / "d4"))}


def part_resume(root: pathlib.Path) -> dict:
    """A 4-device run interrupted at epoch 5 and resumed, against the same run uninterrupted."""
    whole = root / "d4"
    if not whole.exists():
        train_module.train(tiny_config(4), run_dir(root, "d4"), progress=False, evaluate=False)
    broken = run_dir(root, "d4_broken")
    original_write = train_module.MetricsLog.write

    def write_then_interrupt(self, record):
        original_write(self, record)
        if record["epoch"] == 5:
            os.kill(os.getpid(), signal.SIGINT)  # a real Ctrl-C: epoch 5 finishes and is checkpointed

    train_module.MetricsLog.write = write_then_interrupt
    try:
        train_module.train(tiny_config(4), broken, progress=False, evaluate=False)
    except KeyboardInterrupt:
        pass
    train_module.MetricsLog.write = original_write
    saved_at = ckpt.latest_step(broken / "checkpoints")
    train_module.train(tiny_config(4), broken, resume=True, progress=False, evaluate=False)
    pool_a, _ = ckpt.load_pool(whole)
    pool_b, _ = ckpt.load_pool(broken)
    pool_difference = max(float(np.max(np.abs(x - y))) for x, y in zip(jax.tree.leaves(pool_a), jax.tree.leaves(pool_b)))
    return {"saved_at": saved_at, "difference": largest_difference(metrics(whole), metrics(broken)),
            "pool_difference": pool_difference}


def part_select(root: pathlib.Path) -> dict:
    """Pool scores split over 4 devices against 1 device (7 agents: the 4-device chunk is padded)."""
    whole = root / "d4"
    if not whole.exists():
        train_module.train(tiny_config(4), run_dir(root, "d4"), progress=False, evaluate=False)
    config, env = select.load_run(whole)
    actors, info = ckpt.load_pool(whole)
    actors = jax.tree.map(lambda x: np.concatenate([x, x[:3]]), actors)  # 4 + 3 = 7 agents
    scores = {d: select.score_agents(env, config, actors, ("fixed", "square"), 4, 99, devices=d) for d in (1, 4)}
    difference = {k: float(np.max(np.abs(scores[1][k] - scores[4][k]))) for k in scores[1]}
    return {"agents": int(scores[4]["mean_error"].shape[0]), "difference": difference}


def part_sizes(root: pathlib.Path) -> dict:
    """The CLI refuses num_envs not divisible by the device count, before compiling anything."""
    import contextlib
    import io

    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr):
        code = train_module.main(["--preset", "tiny", "--no-progress", "--run-dir", str(root / "bad"),
                                  "--set", "train.devices=4", "train.num_envs=6"])
    return {"code": code, "message": stderr.getvalue()}


def part_refine(root: pathlib.Path) -> dict:
    """The refinement (tiny residual actor, 4 episodes a step) with its episodes on 1 and split over 4 devices:
    the largest differences of the losses and of the refined actor, and the device count of each run's mesh."""
    from uavjax.env.tracking import make_env
    from uavjax.td3.networks import actor_init
    from uavjax.training import refine

    results, mesh_devices = {}, {}
    for devices in (1, 4):
        config = override(preset("tiny"), {"refine": {"iterations": 2, "snapshot_every": 2, "episodes": 4,
                                                      "reference_episodes": 4, "episode_seconds": 0.4,
                                                      "devices": devices}})
        env = make_env(config)
        actor = jax.tree.map(np.asarray, actor_init(config.td3.hidden_sizes, env.observation_size, env.action_size,
                                                    jax.random.PRNGKey(0)))
        programs = refine.compile_refinement(env, config, actor)
        mesh_devices[devices] = programs.mesh.size
        losses = []
        snapshots = refine.refine(env, config, actor, jax.random.PRNGKey(1),
                                  lambda done, chunk_losses, *_: losses.extend(map(float, chunk_losses)), programs)
        results[devices] = (np.array(losses), snapshots[-1][0])
    (one_losses, one_actor), (four_losses, four_actor) = results[1], results[4]
    return {"losses": one_losses.tolist(),
            "loss_difference": float(np.max(np.abs(one_losses - four_losses))),
            "actor_difference": max(float(np.max(np.abs(a - b))) for a, b in
                                    zip(jax.tree.leaves(one_actor), jax.tree.leaves(four_actor))),
            "mesh_devices": mesh_devices[4], "mesh_devices_one": mesh_devices[1]}


def main() -> int:
    """Runs the asked parts, writes their results as JSON."""
    out, parts = pathlib.Path(sys.argv[1]), sys.argv[2:]
    enable_compilation_cache(os.environ.get("UAVJAX_TEST_CACHE") or None)
    assert len(jax.devices()) == 4, jax.devices()
    result = {"devices": len(jax.devices())}
    with tempfile.TemporaryDirectory() as folder:
        root = pathlib.Path(folder)
        for part in parts:
            result[part] = {"train": part_train, "resume": part_resume, "select": part_select,
                            "sizes": part_sizes, "refine": part_refine}[part](root)
    out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
