"""Checkpoints of the full training state (params, optimizer state, target nets, replay buffer,
env states, RNG keys, counters): atomic writes, the last k kept, exact restore.

A checkpoint is one file `ckpt_<chunk>.msgpack` in `<run>/checkpoints/`, written to a temporary
name, flushed and fsynced, then renamed — so a crash mid-write leaves the previous checkpoint as
the latest loadable one and never a half-written file under a checkpoint's name. PRNG keys are
stored as their raw key data and rebuilt on restore, so a resumed run continues bit for bit.

Deviation from the design's "orbax": the leaves' raw bytes behind a small msgpack header (below)
plus an atomic rename do all this in a few lines with no background threads; orbax's async writer
brings more machinery than one process on one host needs. Sharded states (`jaxrl.sharding`) are
gathered to host numpy first (a collective every process joins) and written by process 0 only,
so a checkpoint restores onto any device or process count.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re

import jax
import numpy as np
from flax import serialization

_NAME = re.compile(r"ckpt_(\d+)\.msgpack$")


def _to_host(tree):
    """Typed PRNG keys -> their key data; everything -> numpy (gathered over processes)."""
    from jaxrl.sharding import to_host

    def leaf(x):
        if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            return to_host(jax.random.key_data(x))
        return to_host(x)

    return jax.tree.map(leaf, tree)


# Format 4: a magic line, the length of a msgpack header, the header (each leaf's pytree path,
# dtype, shape and byte range; the SHA-256 of the data; the plain values), then the leaves' raw
# bytes one after another. Keyed by pytree path, any pytree serialises (an env's own state
# types too, e.g. Brax's); the checksum catches a flipped bit that still parses; and no part is
# one msgpack object, whose 4 GiB limit a population's replay buffers pass (nor is the state
# copied twice more on the host, as a nested msgpack body was). Formats 3 (one msgpack body
# with its SHA-256 beside it), 2 (the body alone) and 1 (flax state dicts) are still read.
FORMAT = 4
MAGIC = b"jaxrl-checkpoint-4\n"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: unreadable, corrupt (its checksum), or not this run's
    state. The message names the file and why, in one line."""


def _raw_bytes(a: np.ndarray) -> memoryview:
    """The bytes of a C-contiguous array, any dtype (bfloat16 and PRNG key data included)."""
    return memoryview(a.reshape(-1).view(np.uint8))


def _pack(leaves: dict, extra: dict | None = None) -> list:
    """The pieces of a format-4 file, to be written in order: the state's arrays are not copied
    into one buffer."""
    index, blobs, offset, digest = [], [], 0, hashlib.sha256()
    for key, x in leaves.items():
        a = np.asarray(x, order="C")  # (ascontiguousarray would make a 0-d leaf 1-d)
        blob = _raw_bytes(a)
        digest.update(blob)
        index.append([key, a.dtype.name, list(a.shape), offset, a.nbytes])
        blobs.append(blob)
        offset += a.nbytes
    header = serialization.msgpack_serialize(
        {"format": FORMAT, "leaves": index, "extra": extra or {}, "sha256": digest.hexdigest(),
         "nbytes": offset})
    return [MAGIC, len(header).to_bytes(8, "little"), header, *blobs]


def _dtype(name: str) -> np.dtype:
    return np.dtype(jax.numpy.dtype(name))  # jax's names cover bfloat16 and the float8s too


def _unpack_v4(path: str, data: bytes) -> dict:
    start = len(MAGIC) + 8
    size = int.from_bytes(data[len(MAGIC):start], "little")
    try:
        header = serialization.msgpack_restore(data[start:start + size])
    except Exception as e:
        raise CheckpointError(f"{path} is not a readable checkpoint (its header is truncated or "
                              f"corrupt: {type(e).__name__})") from None
    body = memoryview(data)[start + size:]
    if not isinstance(header, dict) or len(body) != header.get("nbytes"):
        raise CheckpointError(f"{path} is truncated or corrupt ({len(body)} bytes of data, "
                              f"{header.get('nbytes') if isinstance(header, dict) else '?'} "
                              f"expected)")
    if hashlib.sha256(body).hexdigest() != header.get("sha256"):
        raise CheckpointError(f"{path} is corrupt (its checksum does not match)")
    leaves = {}
    for key, dtype, shape, offset, nbytes in header["leaves"]:
        flat = np.frombuffer(data, dtype=np.uint8, count=nbytes, offset=start + size + offset)
        leaves[key] = flat.view(_dtype(dtype)).reshape(shape)
    return {"leaves": leaves, "extra": header["extra"]}


def _unpack(path: str):
    """The content saved at `path` (a dict with "leaves"; format 1: flax's state dict), or a
    CheckpointError naming what is wrong with the file."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise CheckpointError(f"{path} cannot be read: {e.strerror or e}") from None
    if not data:
        raise CheckpointError(f"{path} is empty")
    if data.startswith(MAGIC):
        return _unpack_v4(path, data)
    try:
        raw = serialization.msgpack_restore(data)
    except Exception as e:  # msgpack raises many kinds on truncated or random bytes
        raise CheckpointError(f"{path} is not a readable checkpoint (truncated or corrupt: "
                              f"{type(e).__name__})") from None
    if not isinstance(raw, dict):
        raise CheckpointError(f"{path} is not a checkpoint")
    if raw.get("format") != 3:
        return raw  # formats 1 and 2
    body = raw.get("body")
    if not isinstance(body, bytes) or hashlib.sha256(body).hexdigest() != raw.get("sha256"):
        raise CheckpointError(f"{path} is corrupt (its checksum does not match)")
    return serialization.msgpack_restore(body)


def _leaves_by_path(tree) -> dict:
    return {jax.tree_util.keystr(path): x
            for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]}


def _from_leaves(template, leaves: dict, path: str):
    flat, treedef = jax.tree_util.tree_flatten_with_path(template)
    keys = [jax.tree_util.keystr(p) for p, _ in flat]
    missing = [k for k in keys if k not in leaves]
    if missing or len(keys) != len(leaves):
        raise CheckpointError(f"checkpoint {path} does not match this run's state "
                         f"({len(leaves)} arrays saved, {len(keys)} expected"
                         + (f"; {missing[0]} is missing)" if missing else ")"))
    return jax.tree_util.tree_unflatten(treedef, [leaves[k] for k in keys])


class CheckpointWriteError(RuntimeError):
    """A checkpoint that could not be written (a full disk, a folder gone): the message names
    the file and the system's reason in one line; no partial file is left behind."""


def _write(path: str, pieces: list, crash: bool = False) -> None:
    """Write `pieces` (bytes-like, in order) to `path` atomically: a temporary file, flushed and
    fsynced, then renamed. A CheckpointWriteError where the system refuses, with the temporary
    file removed (a full disk keeps the space it had) and any earlier `path` untouched."""
    tmp = path + ".tmp"
    try:
        with open(tmp, "wb") as f:
            if crash:  # fault injection (tests)
                data = b"".join(pieces)
                f.write(data[: len(data) // 2])
                f.flush()
                os._exit(3)  # die mid-write, as a killed process would
            for piece in pieces:
                f.write(piece)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise CheckpointWriteError(f"cannot write {path}: {e.strerror or e}") from None


def save(directory: str, chunk: int, states, keep: int = 3) -> str:
    """Write `states` as the checkpoint after `chunk` (0-based); keep the newest `keep`. Every
    process calls it (the gather is collective); process 0 writes."""
    path = os.path.join(directory, f"ckpt_{chunk:07d}.msgpack")
    host = _to_host(states)
    if jax.process_index() != 0:
        return path
    os.makedirs(directory, exist_ok=True)
    _write(path, _pack(_leaves_by_path(host)),
           crash=os.environ.get("JAXRL_CRASH_IN_CHECKPOINT") == str(chunk))
    for old in list_checkpoints(directory)[:-keep]:
        os.remove(old)
    return path


def save_tree(path: str, tree, extra: dict) -> None:
    """Write a host pytree of arrays (keyed by pytree path) and a dict of plain values to
    `path`, atomically (one file; a crash leaves the previous one)."""
    _write(path, _pack(_leaves_by_path(tree), extra))


def load_tree(path: str, template) -> tuple[object, dict]:
    """(tree, extra) saved by `save_tree`, the tree in the structure of `template`."""
    raw = _unpack(path)
    tree = _from_leaves(template, raw["leaves"], path)
    for t, x in zip(jax.tree.leaves(template), jax.tree.leaves(tree)):
        _check_shape(path, t, x)
    return tree, raw["extra"]


def _check_shape(path: str, template_leaf, leaf) -> None:
    if np.shape(leaf) != np.shape(template_leaf):
        raise CheckpointError(f"checkpoint {path} does not match this run's state "
                         f"(shape {np.shape(leaf)} where {np.shape(template_leaf)} was expected)")


def list_checkpoints(directory: str) -> list[str]:
    """Complete checkpoint files, oldest first (temporary files are ignored)."""
    paths = [p for p in glob.glob(os.path.join(directory, "ckpt_*.msgpack")) if _NAME.search(p)]
    return sorted(paths, key=lambda p: int(_NAME.search(p).group(1)))


def chunk_of(path: str) -> int:
    return int(_NAME.search(path).group(1))


def restore(path: str, template):
    """Load a checkpoint into the structure (and key types) of `template`; a CheckpointError
    for a file that is unreadable, corrupt or not this run's state."""
    raw = _unpack(path)
    host_template = _to_host(template)
    if "leaves" in raw:
        loaded = _from_leaves(host_template, raw["leaves"], path)
    else:
        try:
            loaded = serialization.from_state_dict(host_template, raw)
        except (ValueError, KeyError, TypeError) as e:
            raise CheckpointError(f"checkpoint {path} does not match this run's state "
                                  f"({str(e).splitlines()[0] if str(e) else type(e).__name__})"
                                  ) from None

    def leaf(t, x):
        if isinstance(t, jax.Array) and jax.dtypes.issubdtype(t.dtype, jax.dtypes.prng_key):
            return jax.random.wrap_key_data(jax.numpy.asarray(x), impl=jax.random.key_impl(t))
        _check_shape(path, t, x)
        return jax.numpy.asarray(x, dtype=t.dtype)

    return jax.tree.map(leaf, template, loaded)


def restore_latest(directory: str, template, report=None) -> tuple[str, object] | None:
    """(path, states) of the newest checkpoint in `directory` that restores into `template`;
    None where there is none. A newer one that cannot be used is skipped, and `report(line)` is
    told which and why; a CheckpointError where checkpoints exist and none can be used."""
    paths = list_checkpoints(directory)
    problems = []
    for path in reversed(paths):
        try:
            return path, restore(path, template)
        except CheckpointError as e:
            problems.append(str(e))
            if report is not None:
                report(f"skipping {os.path.basename(path)}: {e}")
    if paths:
        raise CheckpointError(f"no usable checkpoint in {directory} ({len(paths)} tried; the "
                              f"newest: {problems[0]})")
    return None


class DiskSpaceError(RuntimeError):
    """Not enough free disk for the checkpoints a run will keep."""


def check_space(directory: str, states, keep: int) -> None:
    """Raise DiskSpaceError before training if `directory`'s disk cannot hold `keep` checkpoints
    of `states` (plus one being written, plus a margin for logs and plots).

    The free-byte count can be faked with JAXRL_FAKE_FREE_BYTES (tests)."""
    import shutil

    size = sum(int(getattr(x, "nbytes", 0)) for x in jax.tree.leaves(states))
    need = size * (keep + 1) + (16 << 20)
    probe = os.path.abspath(directory)
    while not os.path.exists(probe):
        probe = os.path.dirname(probe)
    fake = os.environ.get("JAXRL_FAKE_FREE_BYTES")
    free = int(fake) if fake else shutil.disk_usage(probe).free
    if free < need:
        raise DiskSpaceError(f"not enough disk space in {probe}: the run needs about "
                             f"{need / 2**20:.0f} MiB for {keep} checkpoints of "
                             f"{size / 2**20:.1f} MiB, {free / 2**20:.0f} MiB free")
