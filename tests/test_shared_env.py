"""make_env shares one TrackingEnv per static configuration, so compiled programs are reused in a process."""

from __future__ import annotations

import shutil

import jax

from uavjax.config import override
from uavjax.env.tracking import SHARED_ENVS, make_env
from uavjax.presets import preset
from uavjax.sim.model import resolve_mjcf
from uavjax.train import shared_trainer
from uavjax.training import sharding
from uavjax.training.learner import make_stage, make_train


def test_same_env_sections_share_one_env_whatever_the_seed_or_learner():
    base = preset("tiny")
    env = make_env(base)
    assert make_env(override(base, {"train": {"seed": 7}, "td3": {"gamma": 0.9}})) is env
    assert make_env(override(base, {"reward": {"termination_penalty": 3.0}})) is not env
    assert make_env(override(base, {"env": {"episode_seconds": 1.0}})) is not env


def test_an_mjcf_counts_by_its_contents(tmp_path):
    base = preset("tiny")
    source = resolve_mjcf(base.env.mjcf_path)
    copy = tmp_path / "copy.xml"
    shutil.copy(source, copy)
    env = make_env(base)
    assert make_env(override(base, {"env": {"mjcf_path": str(copy)}})) is env  # a run directory's copy
    copy.write_text(source.read_text().replace('mass="0.5"', 'mass="0.6"'))
    heavier = make_env(override(base, {"env": {"mjcf_path": str(copy)}}))
    assert heavier is not env and heavier.quad.mj_model.body_mass.sum() > env.quad.mj_model.body_mass.sum()


def test_the_cache_keeps_only_the_newest_envs():
    base = preset("tiny")
    first = make_env(override(base, {"env": {"episode_seconds": 0.5}}))
    for index in range(SHARED_ENVS):
        make_env(override(base, {"env": {"episode_seconds": 0.6 + 0.1 * index}}))
    assert make_env(override(base, {"env": {"episode_seconds": 0.5}})) is not first


def test_a_later_train_with_other_seed_reuses_the_jitted_trainer():
    def trainer(changes):
        config = override(preset("tiny"), changes)
        env = make_env(config)
        stage = make_stage(config, env, {"fixed": 1.0}, [4.0, 0.2])
        return shared_trainer(config, env, sharding.mesh_for(config), None, jax.random.PRNGKey(0), stage)

    first = trainer({"train": {"seed": 0}})
    assert trainer({"train": {"seed": 1}}) is first
    assert trainer({"td3": {"gamma": 0.9}}) is not first


def test_no_train_state_leaf_is_weak_typed_so_a_resume_reuses_the_compiled_epoch():
    """A checkpoint restores plain float32 arrays; a weak-typed leaf in the fresh state made a resumed run
    trace and compile its epoch a second time (seen: info['target'].direction)."""
    config = preset("tiny")
    env = make_env(config)
    stage = make_stage(config, env, {"fixed": 1.0}, [4.0, 0.2])
    abstract = jax.eval_shape(make_train(config, env).init, jax.random.PRNGKey(0), stage)
    weak = [jax.tree_util.keystr(path) for path, leaf in jax.tree_util.tree_flatten_with_path(abstract)[0]
            if leaf.weak_type]
    assert weak == []


def test_actors_of_other_squashes_on_one_env_get_their_own_compiled_programs():
    """The env is shared across learner settings, so the compiled actor programs are keyed by what the forward pass
    depends on: a soft_clip actor flown through a tanh actor's tracer would be scored as the wrong policy."""
    from uavjax.evaluation.compare import tracer_for
    from uavjax.evaluation.selection import actor_evaluator, actor_network, actor_policy_for

    tanh = preset("tiny")
    soft = override(tanh, {"td3": {"actor_squash": "soft_clip"}})
    env = make_env(tanh)
    assert make_env(soft) is env
    assert actor_network(tanh) != actor_network(soft)
    assert actor_evaluator(env, soft) is not actor_evaluator(env, tanh)
    assert actor_evaluator(env, override(tanh, {"train": {"seed": 3}})) is actor_evaluator(env, tanh)
    assert tracer_for(env, actor_policy_for(soft, env), actor_network(soft)) is not \
        tracer_for(env, actor_policy_for(tanh, env), actor_network(tanh))
