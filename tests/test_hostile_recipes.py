"""Hostile recipes, `--set` values and seeds: refused with exit 2, the file, line and limit named,
no traceback, nothing written, in bounded memory (issue 19, item 2)."""

from __future__ import annotations

import os
import textwrap

import pytest
import yaml
from hostile_helpers import ROOT, assert_refused, files_under, run_limited
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline_core.errors import RecipeError
from pipeline_core.yamlpos import YamlLimitError, load_with_positions

HEAD = "schema_version: 3\nname: hostile\n"
RECIPE = str(ROOT / "recipes" / "left_housing.yaml")


def alias_bomb(levels: int, width: int = 9) -> str:
    lines = [f"l0: &l0 [{', '.join(['x'] * width)}]"]
    for i in range(1, levels):
        lines.append(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * width)}]")
    return HEAD + "\n".join(lines) + "\n"


def test_alias_bomb_is_refused_before_it_grows(tmp_path):
    f = tmp_path / "bomb.yaml"
    f.write_text(alias_bomb(8))  # < 500 bytes, 9**8 = 43 million values if expanded
    assert f.stat().st_size < 500
    r = run_limited(["run", str(f), "--out", str(tmp_path / "out")], as_mb=1024, timeout=60)
    assert_refused(r, f"{f}:", "expands to more than 100000 values", "recipe_nodes",
                   "EARPHONE_CELL_LIMIT_RECIPE_NODES", peak_mb=150)
    assert not (tmp_path / "out").exists()


def test_alias_bomb_limit_is_a_parameter(tmp_path):
    f = tmp_path / "small.yaml"
    f.write_text(alias_bomb(3, 4))  # 4 + 16 + 64 values
    r = run_limited(["validate", str(f)], env={"EARPHONE_CELL_LIMIT_RECIPE_NODES": "50"}, as_mb=1024)
    assert_refused(r, "limit recipe_nodes = 50 nodes")


def test_alias_cycle_is_refused_not_a_recursion_error(tmp_path):
    for body in ("s: &s [*s]\n", "m: &m {<<: *m}\n", "a: &a {b: [1, {c: *a}]}\n"):
        f = tmp_path / "cycle.yaml"
        f.write_text(HEAD + body)
        r = run_limited(["validate", str(f)], as_mb=1024)
        assert_refused(r, f"{f}:3:", "a cycle")
        assert "RecursionError" not in r.stderr


def test_deep_nesting_is_refused(tmp_path):
    f = tmp_path / "deep.yaml"
    f.write_text(HEAD + "x: " + "[" * 5000 + "]" * 5000 + "\n")
    r = run_limited(["validate", str(f)], as_mb=1024)
    assert_refused(r, f"{f}:3:", "nesting deeper than 32 levels", "EARPHONE_CELL_LIMIT_RECIPE_DEPTH")


@pytest.mark.parametrize("target", ["/dev/zero", "fifo", "big.yaml"])
def test_extends_only_regular_files_under_the_size_limit(tmp_path, target):
    if target == "fifo":
        os.mkfifo(tmp_path / "fifo")  # opening it would block forever
    if target == "big.yaml":
        (tmp_path / "big.yaml").write_text(HEAD + "description: '" + "x" * 5000 + "'\n")
    f = tmp_path / "child.yaml"
    f.write_text(f"extends: {target}\n" + HEAD)
    r = run_limited(["validate", str(f)], env={"EARPHONE_CELL_LIMIT_RECIPE_BYTES": "4096"}, as_mb=1024, timeout=30)
    if target == "big.yaml":
        assert_refused(r, "big.yaml", "recipe is 5", "limit recipe_bytes = 4096 bytes", peak_mb=150)
    else:
        assert_refused(r, f"{f}:1:10: extends:", "is not a regular file", peak_mb=150)


def test_recipe_itself_must_be_a_regular_small_file(tmp_path):
    r = run_limited(["validate", "/dev/zero"], as_mb=1024, timeout=30)
    assert_refused(r, "/dev/zero", "a device; expected a regular file", peak_mb=150)


def test_huge_integer_in_file_and_in_set(tmp_path):
    f = tmp_path / "int.yaml"
    f.write_text(HEAD + "seed: " + "9" * 5000 + "\n")
    r = run_limited(["validate", str(f)], as_mb=1024)
    assert_refused(r, f"{f}:3:7:", "out of range", "signed 64 bits")
    r = run_limited(["validate", RECIPE, "--set", "seed=" + "9" * 5000], as_mb=1024)
    assert_refused(r, "--set: seed: value refused: integer", "out of range")


def test_alias_bomb_in_set_is_refused():
    levels = ["l0: &l0 [x,x,x,x,x,x,x,x,x]"] + [f"l{i}: &l{i} [" + ",".join([f"*l{i - 1}"] * 9) + "]"
                                               for i in range(1, 7)]
    r = run_limited(["validate", RECIPE, "--set", "description={" + ", ".join(levels) + "}"], as_mb=1024)
    assert_refused(r, "--set: description: value refused", "recipe_nodes", peak_mb=150)


@pytest.mark.parametrize("seed", ["-1", str(2**32), "9" * 100])
def test_seed_out_of_range(tmp_path, seed):
    r = run_limited(["run", RECIPE, "--seed", seed, "--out", str(tmp_path / "o")], as_mb=None)
    assert_refused(r, "--seed", "0<=x<=4294967295")
    assert not (tmp_path / "o").exists()
    f = tmp_path / "seed.yaml"
    f.write_text(f"extends: {RECIPE}\nseed: {seed if len(seed) < 30 else -5}\n")
    r = run_limited(["run", str(f), "--out", str(tmp_path / "o")], as_mb=None)
    assert_refused(r, f"{f}:2:7: seed:")
    assert files_under(tmp_path / "o") == []


def test_set_value_size_limit():
    r = run_limited(["validate", RECIPE, "--set", "description=" + "x" * 300],
                    env={"EARPHONE_CELL_LIMIT_SET_BYTES": "200"}, as_mb=1024)
    assert_refused(r, "--set: description:", "limit set_bytes = 200 bytes")


def test_bad_limit_value_is_named():
    r = run_limited(["validate", RECIPE], env={"EARPHONE_CELL_LIMIT_RECIPE_BYTES": "lots"}, as_mb=1024)
    assert_refused(r, "EARPHONE_CELL_LIMIT_RECIPE_BYTES", "expected a positive integer")


# ------------------------------------------------------------------ property: the loader never crashes

YAML_BITS = st.sampled_from(["a: 1\n", "- x\n", "&a [1]\n", "*a\n", "{<<: *a}\n", "b: &b {c: *b}\n", "[", "]",
                             "{", "}", ": ", "!!int x\n", "!!float y\n", "!!python/object:os.system x\n",
                             "99999999999999999999999\n", "0x" + "f" * 40 + "\n", "'", '"', "\t", "? ", "<<: 1\n",
                             "!!binary ###\n", "!!timestamp 2020-99-99\n", "- &c [*c]\n", "\n", "  ", "#x\n"])


@settings(max_examples=150, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(YAML_BITS, max_size=12).map("".join))
def test_loader_returns_data_or_a_located_yaml_error(text):
    try:
        load_with_positions(text, "fuzz.yaml", max_depth=8, max_nodes=200)
    except YamlLimitError as exc:
        assert exc.problem_mark is not None
    except yaml.YAMLError:
        pass


@settings(max_examples=60, derandomize=True, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.lists(YAML_BITS, max_size=10).map("".join))
def test_load_recipe_raises_only_recipe_error(tmp_path_factory, text):
    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    f = tmp_path_factory.mktemp("fz") / "r.yaml"
    f.write_text(HEAD + text)
    try:
        load_recipe(f, get_plugins().registry, [f"description={text}"])
    except RecipeError as exc:
        assert all(str(i) for i in exc.issues)


def test_good_recipe_still_loads_with_anchors():
    text = textwrap.dedent("""\
        a: &a {x: 1, y: [1, 2, 3]}
        b: *a
        c: {<<: *a, z: 2}
    """)
    data, pos = load_with_positions(text, "ok.yaml")
    assert data["b"] == {"x": 1, "y": [1, 2, 3]} and data["c"]["z"] == 2 and data["b"] is not data["a"]
    assert pos[("b", "x")].line == 1


def test_docs_limits_lists_every_limit_with_its_default():
    from pipeline_core.limits import LIMITS

    doc = (ROOT / "docs" / "limits.md").read_text()
    for lim in LIMITS.values():
        row = next((line for line in doc.splitlines() if line.startswith(f"| `{lim.name}` |")), None)
        assert row is not None, lim.name
        shown = row.split("|")[2].strip()
        num, _, unit = shown.partition(" ")
        factor = {"KiB": 1 << 10, "MiB": 1 << 20, "GiB": 1 << 30}.get(unit, 1)
        assert int(num.replace(",", "")) * factor == lim.default, (lim.name, shown)
