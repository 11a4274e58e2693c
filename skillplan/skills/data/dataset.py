"""Push datasets on disk: a manifest, sharded ``.npz`` files with checksums, read back as
columns (the torch loader is :mod:`skillplan.skills.data.loader`).

Layout of a dataset directory::

    manifest.json        schema version, identity (seed, pushes, scene, sim settings,
                         bottle mesh hash) and its fingerprint, column spec, split,
                         and the finished shards with row counts and sha256
    shard-00000.npz      rows of pushes [0, S), uncompressed, no pickled objects
    shard-00001.npz      rows of pushes [S, 2S) ...

Shard ``k`` always holds pushes ``[k S, (k + 1) S)`` (the last one fewer), each
push as its nominal row followed by its no-op rows (App. E.4), so which rows a
shard holds never depends on how the collection was run or resumed. Files are
written atomically (temp file + rename, :mod:`skillplan.io`) and read with
``np.load(allow_pickle=False)``. Each shard also stores the dataset fingerprint
and its index, so a stray file from another dataset is recognised.

The train/validation split is by shard and written in the manifest: shard ``k``
is validation when ``k % val_every == val_every - 1`` (the last shard when there
are fewer than ``val_every`` shards but at least two), so a push's no-op rows
never straddle the split.
"""

from __future__ import annotations

import hashlib
import io
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skillplan._schema import Field, parse_table, read_json
from skillplan.io import atomic_write_bytes

__all__ = [
    "COLUMNS",
    "FORMAT",
    "MANIFEST",
    "OBJECT_FILE",
    "OBJECT_MESH",
    "SCHEMA_VERSION",
    "DatasetError",
    "check_shard_list",
    "load_columns",
    "manifest_digest",
    "read_manifest",
    "read_shard",
    "shard_name",
    "shard_split",
    "stale_temp_files",
    "verify_dataset",
    "write_shard",
]

FORMAT = "skillplan-push-dataset"
SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
OBJECT_FILE = "object.toml"
"""A dataset's copy of its object (an object TOML), for any object but the shipped bottle."""
OBJECT_MESH = "object.obj"
"""The mesh the copy names (the object's mesh, bit for bit)."""
_TEMP = re.compile(r"^\.(manifest\.json|shard-\d{5}\.npz|object\.obj|object\.toml)\..+\.tmp$")

COLUMNS: dict[str, tuple[str, tuple[int, ...], str]] = {
    "push_index": ("<i8", (), "index of the push instance (0 .. pushes-1)"),
    "variant": ("<i1", (), "0 for the simulated push, 1..K for its no-op rows"),
    "noop": ("|b1", (), "synthetic no-op row (App. E.4): final pose = initial pose"),
    "seed": ("<i8", (), "the push instance's seed; replays the row bit for bit"),
    "initial_pose": ("<f8", (7,), "object pose before the push, world (xyz, quat xyzw)"),
    "push_start": ("<f8", (7,), "end-effector start pose in the initial object frame"),
    "push_end": ("<f8", (7,), "end-effector end pose in the initial object frame"),
    "final_pose": ("<f8", (7,), "object pose after the push settled, world"),
    "push_height": ("<f8", (), "nominal push height above the counter (m)"),
    "initial_resting": ("<i1", (), "resting pose before: 0 upright, 1 front, 2 back"),
    "final_resting": ("<i1", (), "resting pose after, -1 if in none"),
    "counter_friction": ("<f8", (), "object-counter friction coefficient drawn"),
    "pusher_friction": ("<f8", (), "object-pusher friction coefficient drawn"),
    "settled": ("|b1", (), "the object came to rest within the settle time"),
    "sim_steps": ("<i4", (), "simulator steps (0: missed or no-op, not simulated)"),
    "tracking_error": ("<f8", (), "largest pusher deviation from the segment (m)"),
}
"""Column name -> (NumPy dtype, per-row shape, description)."""


class DatasetError(ValueError):
    """A dataset directory, manifest or shard is missing, foreign or corrupt."""


def shard_name(index: int) -> str:
    """File name of shard ``index``."""
    return f"shard-{index:05d}.npz"


def shard_split(index: int, num_shards: int, val_every: int) -> str:
    """``"val"`` or ``"train"`` for shard ``index`` (see the module docstring)."""
    if val_every <= 1 or num_shards < 2:
        return "train"
    if num_shards < val_every:
        return "val" if index == num_shards - 1 else "train"
    return "val" if index % val_every == val_every - 1 else "train"


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def write_shard(
    directory: str | Path, index: int, columns: dict[str, NDArray], fingerprint: str
) -> dict[str, Any]:
    """Write shard ``index`` atomically; returns its manifest entry (name, rows, sha256)."""
    rows = _check_columns(columns, shard_name(index))
    buf = io.BytesIO()
    arrays: dict[str, Any] = {
        "_fingerprint": np.array(fingerprint),
        "_shard": np.array(index, dtype="<i8"),
        **columns,
    }
    np.savez(buf, **arrays)
    data = buf.getvalue()
    atomic_write_bytes(Path(directory) / shard_name(index), data)
    return {"name": shard_name(index), "index": index, "rows": rows, "sha256": _sha256(data)}


def _check_columns(columns: dict[str, NDArray], name: str) -> int:
    missing = sorted(set(COLUMNS) - set(columns))
    extra = sorted(set(columns) - set(COLUMNS))
    if missing or extra:
        raise DatasetError(f"{name}: columns missing {missing} / unexpected {extra}")
    rows = len(columns["push_index"])
    for key, (dtype, shape, _) in COLUMNS.items():
        col = columns[key]
        if col.dtype != np.dtype(dtype) or col.shape != (rows, *shape):
            raise DatasetError(
                f"{name}: column {key} has dtype {col.dtype} shape {col.shape}, "
                f"expected {np.dtype(dtype)} {(rows, *shape)}"
            )
        if col.dtype.kind == "f" and not bool(np.isfinite(col).all()):
            raise DatasetError(f"{name}: column {key} holds NaN or inf")
    return rows


def read_shard(
    directory: str | Path, entry: dict[str, Any], fingerprint: str, *, verify: bool = True
) -> dict[str, NDArray]:
    """Load one shard, checking checksum, fingerprint, index, columns and row count.

    Raises:
        DatasetError: naming the shard, if anything does not match.
    """
    name = entry["name"]
    path = Path(directory) / name
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DatasetError(f"shard {name} cannot be read: {err.strerror}") from err
    if verify and "sha256" in entry and _sha256(data) != entry["sha256"]:
        raise DatasetError(f"shard {name} is corrupt: sha256 does not match the manifest")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise DatasetError(f"shard {name} is not a readable .npz file: {err}") from err
    if str(arrays.pop("_fingerprint", "")) != fingerprint:
        raise DatasetError(f"shard {name} belongs to a different dataset (fingerprint mismatch)")
    if int(arrays.pop("_shard", -1)) != entry["index"]:
        raise DatasetError(f"shard {name} holds the wrong shard index")
    rows = _check_columns(arrays, f"shard {name}")
    if rows != entry["rows"]:
        raise DatasetError(f"shard {name} has {rows} rows, the manifest says {entry['rows']}")
    return arrays


_COUNT = Field(int, low=0)
_MANIFEST_SCHEMA = {
    "fingerprint": Field(str),
    "seed": _COUNT,
    "pushes": Field(int, low=1),
    "noops_per_push": _COUNT,
    "rows": _COUNT,
    "shard_size": Field(int, low=1),
    "num_shards": Field(int, low=1),
    "scene": Field(dict),
    "split": Field(dict),
    "complete": Field(bool),
}
_ENTRY_SCHEMA = {
    "name": Field(str),
    "index": _COUNT,
    "rows": _COUNT,
    "sha256": Field(str),
    "pushes": _COUNT,
    "split": Field(str),
}


def read_manifest(directory: str | Path) -> dict[str, Any]:
    """Parse and check ``DIR/manifest.json``: format, schema version, the types of its keys.

    Raises:
        DatasetError: if it is missing, unreadable, not this format or another schema,
            or a key the loaders use is missing or of the wrong type (named).
    """
    path = Path(directory) / MANIFEST
    if not path.exists():
        raise DatasetError(f"{directory} holds no {MANIFEST}: not a push dataset")
    try:
        manifest = read_json(path, "manifest")
    except ValueError as err:
        raise DatasetError(f"{path} is corrupt: {err}") from err
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise DatasetError(f"{path} is not a {FORMAT} manifest")
    if manifest.get("schema_version") != SCHEMA_VERSION:
        raise DatasetError(
            f"{path} has schema version {manifest.get('schema_version')}, "
            f"this skillplan reads {SCHEMA_VERSION}"
        )
    try:
        parse_table("manifest", {k: manifest.get(k) for k in _MANIFEST_SCHEMA}, _MANIFEST_SCHEMA)
        parse_table(
            "manifest split",
            manifest["split"],
            {"val_every": Field(int, low=1)} | {"rule": Field(str, required=False)},
        )
        shards = manifest.get("shards")
        if not isinstance(shards, list):
            raise ValueError(f"manifest shards must be a list, got {type(shards).__name__}")
        for i, entry in enumerate(shards):
            parse_table(f"manifest shards[{i}]", entry, _ENTRY_SCHEMA)
    except ValueError as err:
        raise DatasetError(f"{path}: {err}") from err
    return manifest


def check_shard_list(directory: str | Path, manifest: dict[str, Any]) -> None:
    """Account for every shard of a complete dataset: the manifest against the rules and files.

    Each index ``0 .. num_shards - 1`` listed exactly once under its own name, with
    the pushes and rows of its push range and the split of :func:`shard_split`;
    the rows summing to the manifest's; and every ``shard-*.npz`` file in the
    directory listed. A hand-edited manifest that drops, duplicates or relabels a
    shard would otherwise train on the wrong rows.

    Raises:
        DatasetError: naming the first shard that disagrees.
    """
    root = Path(directory)
    repair = f"; collect --resume with the dataset's settings rewrites the manifest of {root}"
    pushes, size, k = manifest["pushes"], manifest["shard_size"], 1 + manifest["noops_per_push"]
    count = -(-pushes // size)
    if manifest["num_shards"] != count or manifest["rows"] != pushes * k:
        raise DatasetError(
            f"{root / MANIFEST}: {pushes} pushes in shards of {size} make {count} shards of "
            f"{pushes * k} rows, it says {manifest['num_shards']} and {manifest['rows']}{repair}"
        )
    listed: dict[int, dict[str, Any]] = {}
    for entry in manifest["shards"]:
        index = entry["index"]
        if index in listed or index >= count:
            what = "twice" if index in listed else f"beyond the last ({count - 1})"
            raise DatasetError(f"{root / MANIFEST} lists shard {index} {what}{repair}")
        in_shard = min(pushes, (index + 1) * size) - index * size
        expected = {
            "name": shard_name(index),
            "pushes": in_shard,
            "rows": in_shard * k,
            "split": shard_split(index, count, manifest["split"]["val_every"]),
        }
        for key, value in expected.items():
            if entry[key] != value:
                raise DatasetError(
                    f"{root / MANIFEST}: shard {index} has {key} {entry[key]!r}, "
                    f"expected {value!r}{repair}"
                )
        listed[index] = entry
    missing = sorted(set(range(count)) - set(listed))
    if missing:
        raise DatasetError(f"{root / MANIFEST} does not list shard {missing[0]}{repair}")
    names = {e["name"] for e in listed.values()}
    stray = sorted(p.name for p in root.glob("shard-*.npz") if p.name not in names)
    if stray:
        raise DatasetError(f"{root / stray[0]} is not listed in {root / MANIFEST}{repair}")


def manifest_digest(directory: str | Path) -> str:
    """sha256 of ``manifest.json`` (the dataset's identity for model cards)."""
    return _sha256((Path(directory) / MANIFEST).read_bytes())


def verify_dataset(directory: str | Path) -> dict[str, Any]:
    """Check a complete dataset: every shard present, uncorrupted, rows exactly as requested.

    Returns:
        ``{"rows", "shards", "pushes"}``.

    Raises:
        DatasetError: naming the first problem (incomplete, a corrupt shard, ...).
    """
    root = Path(directory)
    manifest = read_manifest(root)
    entries = manifest["shards"]
    if not manifest.get("complete") or len(entries) != manifest["num_shards"]:
        raise DatasetError(
            f"{root} is incomplete: {len(entries)} of {manifest['num_shards']} shards; "
            "finish it with skillplan collect --resume"
        )
    check_shard_list(root, manifest)
    k = 1 + manifest["noops_per_push"]
    seen = 0
    for entry in entries:
        cols = read_shard(root, entry, manifest["fingerprint"])
        first = entry["index"] * manifest["shard_size"]
        count = len(cols["push_index"]) // k
        expected = np.repeat(np.arange(first, first + count), k)
        if not np.array_equal(cols["push_index"], expected) or not np.array_equal(
            cols["variant"], np.tile(np.arange(k, dtype="<i1"), count)
        ):
            raise DatasetError(f"shard {entry['name']} does not hold pushes {first}..")
        seen += len(cols["push_index"])
    if seen != manifest["rows"]:
        raise DatasetError(f"{root} holds {seen} rows, expected {manifest['rows']}")
    return {"rows": seen, "shards": len(entries), "pushes": manifest["pushes"]}


def load_columns(
    directory: str | Path, split: str = "all", *, verify: bool = True
) -> tuple[dict[str, NDArray], dict[str, Any]]:
    """All columns of a complete dataset (or a split) as NumPy arrays, and its manifest.

    Raises:
        DatasetError: for an incomplete dataset or a corrupt/foreign shard (named).
        ValueError: for an unknown split.
    """
    from skillplan._validation import check_choice

    check_choice("split", split, ("all", "train", "val"))
    root = Path(directory)
    manifest = read_manifest(root)
    if not manifest.get("complete"):
        raise DatasetError(f"{root} is incomplete; finish it with skillplan collect --resume")
    check_shard_list(root, manifest)
    chosen = [e for e in manifest["shards"] if split == "all" or e["split"] == split]
    if not chosen:
        raise DatasetError(f"{root} has no {split} shards")
    shards = [read_shard(root, e, manifest["fingerprint"], verify=verify) for e in chosen]
    return {k: np.concatenate([s[k] for s in shards]) for k in COLUMNS}, manifest


def stale_temp_files(directory: Path) -> list[Path]:
    """Leftover temp files of interrupted atomic writes (ours only, by name)."""
    return sorted(p for p in directory.iterdir() if _TEMP.match(p.name))
