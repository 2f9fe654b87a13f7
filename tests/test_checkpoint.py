"""The checkpoint file format: every leaf back exactly, the file laid out as its header says,
older formats still read, and a damaged file named in one line."""

import hashlib
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from jaxrl import checkpoint


def _state():
    return {"w": jnp.arange(6.0).reshape(2, 3), "empty": jnp.zeros((0, 4), jnp.int32),
            "scalar": jnp.array(3, jnp.uint8), "half": jnp.full(5, 1.5, jnp.bfloat16),
            "key": jax.random.key(3), "done": jnp.array([True, False]),
            "transposed": jnp.arange(12.0).reshape(3, 4).T, "step": jnp.array(7, jnp.int32)}


def _same(a, b):
    if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
        a, b = jax.random.key_data(a), jax.random.key_data(b)
    return a.dtype == b.dtype and a.shape == b.shape and bool((np.asarray(a) == np.asarray(b)).all())


def test_every_leaf_comes_back_with_its_dtype_and_shape(tmp_path):
    state = _state()
    back = checkpoint.restore(checkpoint.save(str(tmp_path), 0, state), state)
    assert all(_same(state[k], back[k]) for k in state), {k: back[k] for k in state}


def test_the_file_is_a_header_then_each_leafs_raw_bytes(tmp_path):
    """No leaf passes through one msgpack object (whose bin type stops at 4 GiB, which a
    population's replay buffers pass): each leaf's bytes lie in the file where its header entry
    says, and the file is exactly the header plus the leaves."""
    state = _state()
    path = checkpoint.save(str(tmp_path), 0, state)
    data = open(path, "rb").read()
    assert data.startswith(checkpoint.MAGIC)
    start = len(checkpoint.MAGIC) + 8
    size = int.from_bytes(data[len(checkpoint.MAGIC):start], "little")
    header = serialization.msgpack_restore(data[start:start + size])
    host = checkpoint._to_host(state)
    leaves = checkpoint._leaves_by_path(host)
    assert [e[0] for e in header["leaves"]] == list(leaves)
    for key, dtype, shape, offset, nbytes in header["leaves"]:
        raw = data[start + size + offset:start + size + offset + nbytes]
        assert raw == np.asarray(leaves[key], order="C").tobytes(), key
        assert (dtype, tuple(shape)) == (leaves[key].dtype.name, leaves[key].shape)
    assert len(data) == start + size + header["nbytes"]
    assert header["sha256"] == hashlib.sha256(data[start + size:]).hexdigest()


def test_format_3_files_still_restore(tmp_path):
    """A checkpoint written before this format (one msgpack body with its SHA-256 beside it)."""
    state = _state()
    leaves = checkpoint._leaves_by_path(checkpoint._to_host(state))
    body = serialization.msgpack_serialize({"leaves": leaves})
    path = tmp_path / "ckpt_0000000.msgpack"
    path.write_bytes(serialization.msgpack_serialize(
        {"format": 3, "sha256": hashlib.sha256(body).hexdigest(), "body": body}))
    back = checkpoint.restore(str(path), state)
    assert all(_same(state[k], back[k]) for k in state)


@pytest.mark.parametrize("cut", ["header", "data", "one byte"])
def test_a_truncated_file_is_a_one_line_error(tmp_path, cut):
    state = _state()
    path = checkpoint.save(str(tmp_path), 0, state)
    data = open(path, "rb").read()
    keep = {"header": len(checkpoint.MAGIC) + 12, "data": len(data) - 40,
            "one byte": len(data) - 1}[cut]
    with open(path, "wb") as f:
        f.write(data[:keep])
    with pytest.raises(checkpoint.CheckpointError) as e:
        checkpoint.restore(path, state)
    assert path in str(e.value) and "\n" not in str(e.value)


def test_save_tree_keeps_its_plain_values(tmp_path):
    path = str(tmp_path / "best.msgpack")
    tree = {"params": np.arange(4, dtype=np.float32)}
    extra = {"chunks": [3, -1], "scored_by": "greedy", "scores": [[0.5, 12.0]]}
    checkpoint.save_tree(path, tree, extra)
    back, got = checkpoint.load_tree(path, tree)
    assert got == extra and (back["params"] == tree["params"]).all()
    assert os.listdir(tmp_path) == ["best.msgpack"]  # no temporary file left


def _disk_full(monkeypatch):
    def fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint.os, "fsync", fsync)


def test_a_refused_write_names_the_file_and_leaves_the_one_before(tmp_path, monkeypatch):
    state = _state()
    first = checkpoint.save(str(tmp_path), 0, state)
    before = open(first, "rb").read()
    _disk_full(monkeypatch)
    with pytest.raises(checkpoint.CheckpointWriteError) as e:
        checkpoint.save(str(tmp_path), 1, state)
    assert str(e.value) == (f"cannot write {tmp_path}/ckpt_0000001.msgpack: "
                            "No space left on device")
    assert sorted(os.listdir(tmp_path)) == ["ckpt_0000000.msgpack"]  # no temporary file
    assert open(first, "rb").read() == before


ARGV = ["--algo", "a2c", "--total-steps", "2560", "--chunk-updates", "10", "--eval-episodes", "2",
        "--quiet"]


def test_a_last_checkpoint_that_cannot_be_written_still_evaluates_and_reports(
        tmp_path, monkeypatch, capsys):
    """The run's end: the training is not lost with its checkpoint, the summary says which one
    is missing, and the line on stderr says so."""
    import json

    from jaxrl.train import main

    run = tmp_path / "run"
    _disk_full(monkeypatch)
    assert main([*ARGV, "--checkpoint-every", "0", "--out", str(run)]) == 0
    err = capsys.readouterr().err
    want = f"cannot write {run}/checkpoints/ckpt_0000001.msgpack: No space left on device"
    assert f"jaxrl: {want}; the trained states are evaluated all the same" in err, err
    summary = json.loads((run / "summary.json").read_text())
    assert summary["checkpoint_error"] == want
    assert len(summary["eval_return_per_seed"]) == 1
    assert os.listdir(run / "checkpoints") == []


def test_a_checkpoint_inside_the_run_that_cannot_be_written_is_one_line_and_exit_1(
        tmp_path, monkeypatch, capsys):
    from jaxrl.train import main

    run = tmp_path / "run"
    _disk_full(monkeypatch)
    assert main([*ARGV, "--checkpoint-every", "1", "--out", str(run)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"jaxrl.train: error: cannot write {run}/checkpoints/ckpt_0000000.msgpack: No space "
        f"left on device; once it can be written, continue with: python -m jaxrl.train "
        f"--resume {run}"), err
