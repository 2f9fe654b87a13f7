"""Runs in a subprocess for tests/test_sharding.py (XLA_FLAGS and jax.distributed must be set up
before JAX starts). Prints one JSON line of results.

    python tests/sharding_worker.py devices          # 8 fake CPU devices: seeds and envs sharded
    python tests/sharding_worker.py process ADDR I   # process I of 2 (jax.distributed, gloo)
"""

import hashlib
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def flat(tree):
    import jax
    import numpy as np

    return np.concatenate([np.asarray(x, np.float64).ravel() for x in jax.tree.leaves(tree)])


def devices_mode():
    import jax
    import numpy as np

    import envs
    from jaxrl import loop, sharding
    from jaxrl.agents import a2c

    assert len(jax.devices()) == 8, jax.devices()
    env, params = envs.make("CartPole-v1")
    out = {}

    def trained(num_seeds, n_devices, cfg, chunks, updates=5):
        algo = a2c.make(env, params, cfg)
        trainer = loop.make_train(algo, num_seeds, updates)
        states = trainer.init(jax.random.key(0))
        if n_devices > 1:
            shardings = sharding.state_shardings(states, sharding.make_mesh(n_devices), num_seeds,
                                                 cfg.num_envs)
            states = sharding.shard(states, shardings)
            trainer = loop.make_train(algo, num_seeds, updates, state_sharding=shardings)
        before = flat(states.params)
        states, history = loop.run(trainer, states, chunks)
        return before, states, trainer

    # 8 seeds over 1 and 8 devices: 3 chunks of 5 A2C updates.
    cfg = a2c.A2CConfig(num_envs=4, rollout_len=8)
    _, one, _ = trained(8, 1, cfg, 3)
    _, eight, trainer = trained(8, 8, cfg, 3)
    leaf = jax.tree.leaves(eight.params)[0]
    out["seeds_devices_used"] = len(leaf.sharding.device_set)
    out["seeds_traces"] = trainer.traces
    out["seeds_max_abs_diff"] = float(np.max(np.abs(flat(one.params) - flat(eight.params))))
    # A checkpoint of the 8-device state restores onto 1 device (and back onto 8) unchanged.
    import tempfile

    from jaxrl import checkpoint

    with tempfile.TemporaryDirectory() as tmp:
        path = checkpoint.save(tmp, 0, eight)
        on_one = checkpoint.restore(path, one)
        out["restore_1_device_exact"] = bool(np.array_equal(flat(on_one.params),
                                                            flat(eight.params)))
        shardings = sharding.state_shardings(on_one, sharding.make_mesh(8), 8, cfg.num_envs)
        back = sharding.shard(on_one, shardings)
        out["restore_8_devices_exact"] = bool(np.array_equal(flat(back.params),
                                                             flat(eight.params)))

    # One seed, 16 envs sharded over 8 devices; SGD with lr 1 and no clipping, one update: the
    # parameter change is minus the gradient.
    cfg1 = a2c.A2CConfig(num_envs=16, rollout_len=8, optimizer="sgd", lr=1.0, max_grad_norm=1e9)
    b1, s1, _ = trained(1, 1, cfg1, 1, updates=1)
    b8, s8, _ = trained(1, 8, cfg1, 1, updates=1)
    g1, g8 = b1 - flat(s1.params), b8 - flat(s8.params)
    env_leaf = jax.tree.leaves(s8.env)[0]
    out["envs_sharded_over"] = len(env_leaf.sharding.device_set)
    out["envs_param_replicated"] = bool(jax.tree.leaves(s8.params)[0].sharding.is_fully_replicated)
    out["grad_norm"] = float(np.linalg.norm(g1))
    out["grad_max_abs_diff"] = float(np.max(np.abs(g1 - g8)))

    # PBT with its members sharded: 2 seeds x 4 members over 8 devices and over 1, 6 chunks of
    # 4 updates, an exploit every 2 chunks; the host's ranking and lineage the same.
    from jaxrl.config import RunConfig
    from jaxrl.run import train

    cfg_p = a2c.A2CConfig(num_envs=8, rollout_len=8)
    pbt_out = {}
    for devices in ("1", "8"):
        run = RunConfig(algo="a2c", total_steps=1_536, chunk_updates=4, checkpoint_every=0,
                        eval_episodes=2, pbt=4, pbt_interval=2, num_seeds=2,
                        pbt_fields=("lr", "ent_coef"), devices=devices)
        with tempfile.TemporaryDirectory() as tmp:
            summary = train(run, cfg_p, quiet=True, out_dir=tmp)
            with open(os.path.join(tmp, "pbt.csv")) as f:
                pbt_out[devices] = (f.read(), summary)
    one_csv, one_summary = pbt_out["1"]
    eight_csv, eight_summary = pbt_out["8"]
    out["pbt_exploits"] = eight_summary["pbt"]["exploits"]
    out["pbt_compiles"] = eight_summary["compiles"]
    out["pbt_devices_used"] = len(jax.tree.leaves(eight_summary["states"].params)[0]
                                  .sharding.device_set)
    def lineage(text):  # every column but the score (float rounding may move its last digits)
        return [r.split(",")[:4] + r.split(",")[5:] for r in text.splitlines()]

    out["pbt_rows"] = len(eight_csv.splitlines())
    out["pbt_same_lineage"] = lineage(one_csv) == lineage(eight_csv)
    out["pbt_max_abs_diff"] = float(np.max(np.abs(flat(one_summary["states"].params)
                                                  - flat(eight_summary["states"].params))))
    print(json.dumps(out))


def process_mode(address, index, out_dir):
    from jaxrl import sharding

    sharding.initialize(address, 2, int(index))
    import jax

    from jaxrl.flags import parse_args
    from jaxrl.run import train

    run, cfg, _ = parse_args(["--algo", "a2c", "--num-seeds", "2", "--devices", "all",
                              "--total-steps", "2048", "--chunk-updates", "4", "--num-envs", "4",
                              "--rollout-len", "8", "--eval-episodes", "2", "--out", out_dir])
    summary = train(run, cfg, quiet=True, out_dir=out_dir)
    params = sharding.to_host(jax.tree.leaves(summary["states"].params)[0])
    full = [sharding.to_host(x) for x in jax.tree.leaves(summary["states"].params)]
    digest = hashlib.sha256(b"".join(x.tobytes() for x in full)).hexdigest()
    print(json.dumps({"process": jax.process_index(), "processes": jax.process_count(),
                      "devices": len(jax.devices()), "digest": digest,
                      "shape": list(params.shape), "eval": summary["eval_return_per_seed"]}))


if __name__ == "__main__":
    if sys.argv[1] == "devices":
        devices_mode()
    else:
        process_mode(*sys.argv[2:5])
