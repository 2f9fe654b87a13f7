"""Scale-out on the CPU: 8 fake devices in one process, and two processes with jax.distributed.

Both run in subprocesses (tests/sharding_worker.py): the device count and jax.distributed must be
set before JAX starts, and this test process has started it already.
"""

import json
import os
import socket
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "tests", "sharding_worker.py")


def _env(**extra):
    env = dict(os.environ, PYTHONPATH=ROOT, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    env.update(extra)
    return env


def _last_json(text):
    return json.loads([line for line in text.splitlines() if line.startswith("{")][-1])


@pytest.fixture(scope="module")
def eight_devices():
    p = subprocess.run([sys.executable, WORKER, "devices"], capture_output=True, text=True,
                       env=_env(XLA_FLAGS="--xla_force_host_platform_device_count=8"),
                       timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return _last_json(p.stdout)


def test_eight_seeds_sharded_over_eight_devices_match_one_device(eight_devices):
    r = eight_devices
    assert r["seeds_devices_used"] == 8 and r["seeds_traces"] == 1
    # Not bitwise: XLA's CPU kernels for a batch of 8 seeds and of 1 seed per device add in
    # different orders; after 15 A2C updates the parameters agree to float32 rounding (6e-8
    # measured).
    assert r["seeds_max_abs_diff"] <= 1e-6, r


def test_one_seed_with_its_envs_sharded_has_the_one_device_gradient(eight_devices):
    r = eight_devices
    assert r["envs_sharded_over"] == 8 and r["envs_param_replicated"]
    assert r["grad_norm"] > 0.1  # a real gradient, not a zero one
    assert r["grad_max_abs_diff"] <= 1e-6, r  # 1.8e-7 measured: the all-reduce's order


def test_pbt_members_sharded_over_eight_devices_keep_the_one_device_lineage(eight_devices):
    r = eight_devices
    assert r["pbt_exploits"] == 2 and r["pbt_compiles"] == 1, r
    assert r["pbt_rows"] == 1 + 2 * 8, r  # the header and a row per run per exploit
    assert r["pbt_devices_used"] == 8, r
    assert r["pbt_same_lineage"], r  # the same parents and hyper-parameters at each exploit
    assert r["pbt_max_abs_diff"] <= 1e-5, r


def test_checkpoints_restore_onto_another_device_count(eight_devices):
    assert eight_devices["restore_1_device_exact"] and eight_devices["restore_8_devices_exact"]


def test_two_processes_train_together_and_agree(tmp_path):
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    out = tmp_path / "run"
    procs = [subprocess.Popen([sys.executable, WORKER, "process", f"localhost:{port}", str(i),
                               str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=_env()) for i in range(2)]
    results = []
    for p in procs:
        stdout, stderr = p.communicate(timeout=600)
        assert p.returncode == 0, stderr[-3000:]
        results.append(_last_json(stdout))
    assert [r["process"] for r in results] == [0, 1]
    assert all(r["processes"] == 2 and r["devices"] == 2 for r in results)
    assert results[0]["digest"] == results[1]["digest"]  # the same parameters on both
    assert results[0]["eval"] == results[1]["eval"] and results[0]["shape"][0] == 2
    # Process 0 alone wrote the run folder, checkpoints included.
    assert (out / "summary.json").exists() and (out / "metrics.csv").exists()
    assert len(list((out / "checkpoints").glob("ckpt_*.msgpack"))) >= 1
