"""Every reader's limits, in one table (docs/limits.md lists them).

A limit is a documented default; where raising it makes sense, the environment variable
``EARPHONE_CELL_LIMIT_<NAME>`` (upper case) sets it for one run, e.g.
``EARPHONE_CELL_LIMIT_CSV_ROWS=500000 pipeline train ...``. A reader that refuses input names
the file (line, field) and the limit with that variable, exits 2 and writes nothing.

Light: standard library and pydantic only (the core imports it).
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

from pydantic import Field

from .errors import Issue, UserInputError

if TYPE_CHECKING:
    import click

ENV_PREFIX = "EARPHONE_CELL_LIMIT_"

#: seeds: every random source (numpy's SeedSequence, scikit-learn's random_state) takes 0..2**32-1
SEED_MAX = 2**32 - 1
#: integers in a recipe (file or --set): a signed 64-bit range; not raisable
INT_ABS_MAX = 2**63 - 1


@dataclass(frozen=True)
class Limit:
    name: str
    default: int
    unit: str
    what: str

    @property
    def env(self) -> str:
        return ENV_PREFIX + self.name.upper()


_LIMITS = [
    # recipes
    Limit("recipe_bytes", 1 << 20, "bytes", "size of a recipe file and of each `extends:` base"),
    Limit("recipe_depth", 32, "levels", "nesting of mappings and lists in a recipe"),
    Limit("recipe_nodes", 100_000, "nodes", "values in a recipe after expanding every YAML alias"),
    Limit("set_bytes", 64 << 10, "bytes", "one `--set KEY=VALUE`"),
    # taught datasets (CSV)
    Limit("csv_bytes", 64 << 20, "bytes", "size of a dataset CSV"),
    Limit("csv_line_bytes", 64 << 10, "bytes", "one line of a dataset CSV"),
    Limit("csv_rows", 200_000, "rows", "data rows of a dataset CSV"),
    Limit("csv_columns", 64, "columns", "columns of a dataset CSV"),
    Limit("csv_issues", 100, "problems", "problems listed before a dataset is refused without reading on"),
    # model files (.npz)
    Limit("model_bytes", 1 << 30, "bytes", "size of a model file"),
    Limit("model_members", 64, "arrays", "arrays in a model file"),
    Limit("model_array_bytes", 512 << 20, "bytes", "one array of a model file, as declared in its header"),
    Limit("model_meta_bytes", 1 << 20, "bytes", "the JSON metadata of a model file"),
    # learning
    Limit("gp_train_rows", 5_000, "rows", "training rows of a Gaussian-process fit (memory grows as rows²)"),
    Limit("predict_batch_bytes", 64 << 20, "bytes", "working memory of one batch of a closed-form prediction"),
    # scanner passes
    Limit("scan_bytes", 2 << 30, "bytes", "working memory of one simulated scanner pass (rays, heights, points), "
                                          "estimated from its parameters before it starts"),
    # scenes and models for matching
    Limit("scene_bytes", 1 << 30, "bytes", "size of a scene or model file (point cloud, mesh, height map)"),
    Limit("scene_points", 20_000_000, "points", "points of a scene, vertices of a mesh"),
    Limit("mesh_triangles", 10_000_000, "triangles", "triangles of a model mesh"),
    Limit("heightmap_pixels", 100_000_000, "pixels", "pixels of a height map"),
    Limit("coord_abs", 1_000_000, "file units", "largest absolute coordinate in a scene or model file"),
]
LIMITS: dict[str, Limit] = {lim.name: lim for lim in _LIMITS}


def limit(name: str) -> int:
    """The limit in force: the environment's ``EARPHONE_CELL_LIMIT_<NAME>`` or the default."""
    lim = LIMITS[name]
    raw = os.environ.get(lim.env)
    if raw is None or not raw.strip():
        return lim.default
    try:
        value = int(raw.strip().replace("_", ""))
    except ValueError:
        value = -1
    if value < 1 or value > 1 << 62:
        raise UserInputError([Issue(lim.env, None, None, "", f"expected a positive integer ({lim.unit}), "
                                                             f"got {raw[:40]!r}")])
    return value


def describe(name: str) -> str:
    """``limit recipe_bytes = 1048576 bytes (raise with EARPHONE_CELL_LIMIT_RECIPE_BYTES)``"""
    lim = LIMITS[name]
    return f"limit {name} = {limit(name)} {lim.unit} (raise with {lim.env})"


def refuse(file: str, name: str, message: str, line: int | None = None, col: int | None = None,
           field: str = "") -> UserInputError:
    """A UserInputError for input over limit ``name``: ``FILE:LINE:COL: field: message; limit ...``."""
    return UserInputError([Issue(file, line, col, field, f"{message}; {describe(name)}")])


def read_bounded(path: str | os.PathLike[str], name: str, *, what: str = "file", field: str = "") -> bytes:
    """The bytes of a *regular* file no larger than limit ``name``.

    Refuses devices, FIFOs, sockets and directories before reading (``/dev/zero`` and a FIFO
    neither fill memory nor hang) and reads at most limit + 1 bytes, so a file growing while
    it is read is refused too. ``FileNotFoundError`` is left to the caller.
    """
    file = str(path)
    cap = limit(name)
    fd = os.open(file, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file")
            raise UserInputError([Issue(file, None, None, field, f"{what} is {kind}; expected a regular file")])
        if st.st_size > cap:
            raise refuse(file, name, f"{what} is {st.st_size} bytes", field=field)
        chunks, total = [], 0
        while total <= cap:
            chunk = os.read(fd, min(1 << 20, cap + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > cap:
            raise refuse(file, name, f"{what} is over {cap} bytes", field=field)
        return b"".join(chunks)
    finally:
        os.close(fd)


def check_regular(path: str | os.PathLike[str], name: str, *, what: str = "file", field: str = "") -> int:
    """Size of ``path`` if it is a regular file within limit ``name`` (for readers that stream)."""
    file = str(path)
    st = os.stat(file)
    if not stat.S_ISREG(st.st_mode):
        raise UserInputError([Issue(file, None, None, field, f"{what} is not a regular file")])
    if st.st_size > limit(name):
        raise refuse(file, name, f"{what} is {st.st_size} bytes", field=field)
    return st.st_size


#: a seed field of a recipe or a plugin's parameters
Seed = Annotated[int, Field(ge=0, le=SEED_MAX)]


def seed_type() -> click.IntRange:
    """The click type of a ``--seed`` option: 0..2**32-1."""
    import click

    return click.IntRange(0, SEED_MAX)
