"""`python -m uavjax.export RUN_DIR`: the run's chosen actor as standalone files.

Which actor: the one selection.json chose (`python -m uavjax.select RUN_DIR`), else the final
agent (the last snapshot of the pool), or any pool index with --agent. Writes to RUN_DIR/export/
(or --out):

    policy.npz    plain numpy weights + metadata; forward pass in uavjax/deploy/numpy_policy.py (numpy only)
    policy.onnx   the same MLP as an ONNX graph (MatMul + Add, Relu, Tanh; opset 17), inputs
                  obs (N, 13) float32, outputs action (N, 2) in [-1, 1] and velocity_command_m_s
                  (N, 2) = action * env.max_speed_m_s; needs the `onnx` package (extra `export`)
    policy.json   the metadata alone (observation fields, action scale, config, source)

Fly the export on the plain C engine with `python -m uavjax.fly_c_engine RUN_DIR/export/policy.npz`.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import jax
import numpy as np

from uavjax.training import checkpoint as ckpt
from uavjax.config import ConfigError, from_dict
from uavjax.env.observation import ACTION_SIZE, OBS_FIELDS, OBS_SIZE

ONNX_OPSET = 17


def actor_layers(actor_params) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(kernels, biases) of a flax Actor's MLP, input layer first, as float32 numpy arrays."""
    mlp = actor_params["params"]["MLP_0"]
    names = sorted(mlp, key=lambda name: int(name.split("_")[1]))
    return ([np.asarray(mlp[n]["kernel"], np.float32) for n in names],
            [np.asarray(mlp[n]["bias"], np.float32) for n in names])


def choose_agent(run_dir: pathlib.Path, pool_size: int, agent: int | None) -> tuple[int, str]:
    """(pool index, why): --agent, else selection.json's choice, else the final agent."""
    if agent is not None:
        how = "given with --agent"
    elif (run_dir / "selection.json").is_file():
        agent, how = int(ckpt.read_json(run_dir / "selection.json")["chosen"]), "chosen by selection.json"
    else:
        agent, how = pool_size - 1, "final agent (no selection.json)"
    if not 0 <= agent < pool_size:
        raise ckpt.CheckpointError(f"{run_dir}: agent {agent} is not in the pool of {pool_size}")
    return agent, how


def export_metadata(config_dict: dict, run_dir: pathlib.Path, agent: int, how: str, info: dict, layers) -> dict:
    """What a user of the exported weights needs besides them."""
    config = from_dict(config_dict)
    return {
        "format": "uavjax actor MLP: x -> relu(x @ kernel_i + bias_i) ..., tanh on the last layer",
        "observation": {"size": OBS_SIZE, "fields": [list(f) for f in OBS_FIELDS]},
        "action": {"size": ACTION_SIZE, "range": [-1.0, 1.0], "max_speed_m_s": config.env.max_speed_m_s,
                   "meaning": "world velocity command (y, z) = action * max_speed_m_s"},
        "layer_sizes": [int(layers[0].shape[0])] + [int(k.shape[1]) for k in layers],
        "source": {"run_dir": str(run_dir), "agent": agent, "how": how, "snapshot": info},
        "config": config_dict,
    }


def onnx_model(kernels, biases, max_speed_m_s: float):
    """The actor as an onnx.ModelProto (written with onnx.helper; batch dimension left free)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes, initializers, x = [], [], "obs"
    for index, (kernel, bias) in enumerate(zip(kernels, biases)):
        initializers += [numpy_helper.from_array(kernel, f"kernel_{index}"), numpy_helper.from_array(bias, f"bias_{index}")]
        nodes += [helper.make_node("MatMul", [x, f"kernel_{index}"], [f"matmul_{index}"]),
                  helper.make_node("Add", [f"matmul_{index}", f"bias_{index}"], [f"pre_{index}"])]
        last = index == len(kernels) - 1
        x = "action" if last else f"hidden_{index}"
        nodes.append(helper.make_node("Tanh" if last else "Relu", [f"pre_{index}"], [x]))
    initializers.append(numpy_helper.from_array(np.asarray(max_speed_m_s, np.float32), "max_speed_m_s"))
    nodes.append(helper.make_node("Mul", ["action", "max_speed_m_s"], ["velocity_command_m_s"]))
    graph = helper.make_graph(
        nodes, "uavjax_actor",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", int(kernels[0].shape[0])])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", int(kernels[-1].shape[1])]),
         helper.make_tensor_value_info("velocity_command_m_s", TensorProto.FLOAT, ["batch", int(kernels[-1].shape[1])])],
        initializers,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", ONNX_OPSET)], producer_name="uavjax")
    onnx.checker.check_model(model)
    return model


def export_run(run_dir, out_dir=None, agent: int | None = None, onnx: bool = True) -> dict:
    """Writes policy.npz (+ policy.onnx) and policy.json for one actor of a run; returns {kind: path}."""
    run_dir = pathlib.Path(run_dir)
    out_dir = run_dir / "export" if out_dir is None else pathlib.Path(out_dir)
    saved = ckpt.read_json(run_dir / "config.json")
    pool, pool_info = ckpt.load_pool(run_dir)
    agent, how = choose_agent(run_dir, len(pool_info), agent)
    kernels, biases = actor_layers(jax.tree.map(lambda leaf: np.asarray(leaf)[agent], pool))
    metadata = export_metadata(saved["config"], run_dir, agent, how, pool_info[agent], kernels)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"npz": out_dir / "policy.npz", "json": out_dir / "policy.json"}
    arrays = {f"kernel_{i}": k for i, k in enumerate(kernels)} | {f"bias_{i}": b for i, b in enumerate(biases)}
    np.savez(paths["npz"], metadata=np.asarray(json.dumps(metadata)), **arrays)
    ckpt.write_json(paths["json"], metadata)
    if onnx:
        import onnx as onnx_package

        paths["onnx"] = out_dir / "policy.onnx"
        onnx_package.save(onnx_model(kernels, biases, metadata["action"]["max_speed_m_s"]), str(paths["onnx"]))
    return {"agent": agent, "how": how, **{k: str(v) for k, v in paths.items()}}


def main(argv=None) -> int:
    """CLI entry point."""
    parser = argparse.ArgumentParser(prog="python -m uavjax.export", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--out", help="output folder (default RUN_DIR/export)")
    parser.add_argument("--agent", type=int, help="pool index to export (default: selection.json's choice, else the last)")
    parser.add_argument("--no-onnx", action="store_true", help="skip policy.onnx (no onnx package needed)")
    args = parser.parse_args(argv)
    try:
        written = export_run(pathlib.Path(args.run_dir), args.out, args.agent, onnx=not args.no_onnx)
    except (ConfigError, ckpt.CheckpointError, OSError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except ImportError as error:
        print(f"error: {error}; install the extra: pip install 'uavjax[export]' (or pass --no-onnx)", file=sys.stderr)
        return 2
    print(f"exported agent {written['agent']} ({written['how']}) of {args.run_dir}:")
    for kind in ("npz", "onnx", "json"):
        if kind in written:
            print(f"  {written[kind]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
