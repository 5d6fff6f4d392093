"""pipeline_core.validation: one conversion of pydantic errors into located issues, for recipes and options."""

from __future__ import annotations

import textwrap
from typing import Annotated, ClassVar

import pytest
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator

from pipeline_core.errors import UserInputError
from pipeline_core.validation import issues_from_validation, validate
from pipeline_core.yamlpos import load_with_positions


class Inner(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tilt_deg: float = Field(3.0, gt=0, le=15)
    offset_mm: float = 0.6


def _positive(v: int) -> int:
    if v < 0:
        raise ValueError("must be >= 0")
    return v


class Outer(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str
    probe: Inner = Field(default_factory=Inner)
    steps: list[Inner] = Field(default_factory=list)
    either: Annotated[int, AfterValidator(_positive)] | list[int] = 0

    @field_validator("name")
    @classmethod
    def _named(cls, v: str) -> str:
        if not v.isidentifier():
            raise ValueError(f"{v!r} is not an identifier")
        return v


def _issues(model, data, file="--opt", **kw):
    with pytest.raises(ValidationError) as exc:
        model.model_validate(data)
    return [str(i) for i in issues_from_validation(exc.value, model, file, **kw)]


def test_option_issues_name_the_option_the_field_and_a_close_key():
    assert _issues(Inner, {"tilt_dg": 2.0}, "--teach") == ["--teach: tilt_dg: unknown key 'tilt_dg'; did you mean "
                                                           "'tilt_deg'?"]
    assert _issues(Inner, {"zzz": 2.0}) == ["--opt: zzz: unknown key 'zzz' (allowed: tilt_deg, offset_mm)"]
    assert _issues(Inner, {"tilt_deg": 90}) == ["--opt: tilt_deg: Input should be less than or equal to 15 (got 90)"]
    assert _issues(Outer, {}) == ["--opt: name: required field is missing"]


def test_nested_keys_get_the_holding_models_suggestion_and_the_prefix():
    got = _issues(Outer, {"name": "a", "probe": {"offset_m": 1}, "steps": [{}, {"tilt_dgr": 1}]}, "r.yaml",
                  prefix=("stages", 2, "params"))
    assert got == ["r.yaml: stages.2.params.probe.offset_m: unknown key 'offset_m'; did you mean 'offset_mm'?",
                   "r.yaml: stages.2.params.steps.1.tilt_dgr: unknown key 'tilt_dgr'; did you mean 'tilt_deg'?"]


def test_union_members_and_validator_names_leave_the_field_path():
    got = _issues(Outer, {"name": "not one", "either": -1})
    assert got == ["--opt: name: Value error, 'not one' is not an identifier",
                   "--opt: either: Value error, must be >= 0",
                   "--opt: either: Input should be a valid list (got -1)"]


def test_positions_locate_keys_and_values_in_the_yaml():
    text = textwrap.dedent("""\
        name: ok
        probe:
          tilt_deg: 40
          offst_mm: 1
        """)
    data, pos = load_with_positions(text, "cell.yaml")
    got = _issues(Outer, data, "cell.yaml", pos=pos)
    assert got == ["cell.yaml:3:13: probe.tilt_deg: Input should be less than or equal to 15 (got 40)",  # the value
                   "cell.yaml:4:3: probe.offst_mm: unknown key 'offst_mm'; did you mean 'offset_mm'?"]  # the key


def test_validate_returns_the_model_or_raises_exit_2_with_every_issue():
    assert validate(Inner, {"tilt_deg": 2.0}, "--teach").tilt_deg == 2.0
    with pytest.raises(UserInputError) as exc:
        validate(Inner, {"tilt_deg": 0, "bogus": 1}, "--teach")
    assert exc.value.exit_code == 2 and len(exc.value.issues) == 2
    assert {i.field for i in exc.value.issues} == {"tilt_deg", "bogus"}


def test_the_learning_options_use_it():
    from learning_helpers import method

    from earphone_plugins.learning.cellrun import teach_params
    from earphone_plugins.learning.methods import parse_params

    with pytest.raises(UserInputError, match=r"--teach: probe.tilt_dg: unknown key 'tilt_dg'; did you mean "
                                             r"'tilt_deg'\?"):
        teach_params({"probe.tilt_dg": 2})  # a dotted key goes into its block (the shared probe block)
    with pytest.raises(UserInputError, match=r"--param gpr: n_restart: unknown key 'n_restart'; did you mean "
                                             r"'n_restarts'\?"):
        parse_params(method("gpr"), {"n_restart": 2}, "--param gpr")


class Renamed(BaseModel):
    """A model whose keys moved into a block: ``moved_keys`` names the new place of each old key."""

    model_config = ConfigDict(extra="forbid")
    moved_keys: ClassVar[dict[str, str]] = {"probe_tilt_deg": "probe.tilt_deg"}

    probe: Inner = Field(default_factory=Inner)


def test_a_moved_key_names_its_new_place():
    assert _issues(Renamed, {"probe_tilt_deg": 4.0}, "r.yaml", prefix=("stages", 2, "params")) == [
        "r.yaml: stages.2.params.probe_tilt_deg: 'probe_tilt_deg' moved to 'probe.tilt_deg': write it as "
        "stages.2.params.probe.tilt_deg"]
    assert _issues(Renamed, {"probe_tilt_dg": 4.0}) == ["--opt: probe_tilt_dg: unknown key 'probe_tilt_dg' "
                                                         "(allowed: probe)"]
