"""Table III reproduction: teach on Pose 0 at 8°, test on Poses 0, 1, 2 at 15°.

Data come from the analytic contact model (:mod:`.contact_model`, ``--source model``) or
from ``pipeline teach`` on the recipe's cell (``--source cell``). The methods are the
recipe's regressor stages of this plugin.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .contact_model import DEFAULT_POSES, ContactModelParams, generate
from .dataset import Dataset, load_dataset, write_dataset

TRAIN: dict = {"pose": 0, "n_points": 45, "spacing_deg": 8.0}
TEST: dict = {"poses": (0, 1, 2), "n_points": 24, "spacing_deg": 15.0}


@dataclass
class Table3Data:
    train: Dataset
    tests: list[Dataset]
    poses: list[int]


def _seed(base: int, k: int) -> int:
    return int(np.random.SeedSequence([base, k]).generate_state(1)[0])


def model_datasets(variant, seed: int, out_dir: Path, params: ContactModelParams | None = None) -> Table3Data:
    """Generate and write the four datasets (CSV + sidecar) from the contact model."""
    out_dir = Path(out_dir)

    def make(pose: int, n: int, spacing: float, name: str, k: int) -> Dataset:
        d = generate(variant, DEFAULT_POSES[pose], n_points=n, spacing_deg=spacing, seed=_seed(seed, k),
                     params=params)
        side = {"source": "contact_model", "variant": variant.model_dump(mode="json"), "pose": pose,
                "pose_spec": DEFAULT_POSES[pose].model_dump(mode="json"), "spacing_deg": spacing,
                "sensor": "analytic (Gamma SI-130-10 noise)", "tare": "ideal (no gravity load)",
                "seed": _seed(seed, k), "contact_model": (params or ContactModelParams()).model_dump(mode="json")}
        path = out_dir / name
        write_dataset(path, d["wrench"], d["theta_deg"],
                      {"pose": [pose] * n, "point": list(range(n)), "phi_deg": [f"{x:.1f}" for x in d["phi_deg"]],
                       "contact": d["kind"]}, side)
        return load_dataset(path)

    train = make(TRAIN["pose"], TRAIN["n_points"], TRAIN["spacing_deg"], "train_pose0_8deg.csv", 0)
    tests = [make(p, TEST["n_points"], TEST["spacing_deg"], f"test_pose{p}_15deg.csv", 10 + p) for p in TEST["poses"]]
    return Table3Data(train, tests, list(TEST["poses"]))


def recipe_methods(loaded) -> list[tuple[str, str]]:
    """(stage name, method) of the recipe's regressor stages that are installed theta methods."""
    from .registry import installed_methods

    known = installed_methods()
    return [(st.key, st.plugin) for st in loaded.recipe.stages if st.kind == "regressor" and st.plugin in known]


def cell_datasets(loaded, out_dir: Path, console=None, seed: int | None = None,
                  horn_pose: str | None = None, overrides: list[str] | None = None) -> Table3Data:
    """Teach the four datasets on the recipe's cell, one fresh cell per pose (the robot backend
    must take ``scene.housing_pose: pose0|pose1|pose2``, as ``sim_ur5`` does)."""
    import contextlib

    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    from .cellrun import run_teach
    from .teach import TeachParams

    out_dir = Path(out_dir)
    plan = [(TRAIN["pose"], TRAIN["n_points"], TRAIN["spacing_deg"], "train_pose0_8deg.csv", 0)]
    plan += [(p, TEST["n_points"], TEST["spacing_deg"], f"test_pose{p}_15deg.csv", 10 + p) for p in TEST["poses"]]
    base = loaded.recipe.seed if seed is None else seed
    sets = []
    for pose, n, spacing, name, k in plan:
        # the contact model's outlier rates: line contacts become mis-tilted presses, interferences drags
        spec = DEFAULT_POSES[pose]
        tp = TeachParams(n_points=n, spacing_deg=spacing, seed=_seed(base, k), non_point_prob=spec.p_line,
                         interference_prob=spec.p_interference)
        sets_ = [*(overrides or []), f"cell.robot.params.scene.housing_pose=pose{pose}"]
        sets_ += [f"seed={seed}"] if seed is not None else []
        posed = load_recipe(loaded.path, get_plugins().registry, sets_, check_files=False)
        with contextlib.ExitStack() as stack:
            run_teach(posed, tp, out_dir / name, stack, mode="scripted",
                      pose=pose, horn_pose=horn_pose, console=console)
        sets.append(load_dataset(out_dir / name))
    return Table3Data(sets[0], sets[1:], list(TEST["poses"]))


# --------------------------------------------------------------------------- repeats with uncertainty (issue 17)

#: the paper's method, against which every other method is compared pairwise
REFERENCE = "adaboost_gpr"


def cached_datasets(folder: Path) -> Table3Data | None:
    """The four datasets a previous run wrote into ``folder`` (``--reuse``), or None if one is missing."""
    folder = Path(folder)
    names = ["train_pose0_8deg.csv", *(f"test_pose{p}_15deg.csv" for p in TEST["poses"])]
    if not all((folder / n).is_file() for n in names):
        return None
    sets = [load_dataset(folder / n) for n in names]
    return Table3Data(sets[0], sets[1:], list(TEST["poses"]))


def per_repeat(evs: list, names: list[str], key: str = "rmse_deg") -> dict[str, np.ndarray]:
    """(repeats, poses) array of ``key`` per method."""
    return {n: np.array([ev.methods[n][key] for ev in evs], float) for n in names}


def uncertainty_json(evs: list, names: list[str], poses: list[int], reference: str = REFERENCE) -> dict:
    """The issue-17 layout: per method and pose the mean RMSE with its 95 % bootstrap interval (and the
    trimmed RMSE's), per method the paired difference against ``reference`` (if it ran)."""
    from .stats import BOOT_SEED, LEVEL, N_BOOT, summarize

    ref = reference if reference in names else None
    raw = summarize(per_repeat(evs, names), poses, ref)
    trimmed = summarize(per_repeat(evs, names, "rmse_trimmed_deg"), poses, ref, key="rmse_trimmed")
    for name in names:
        for pose in poses:
            k = f"pose{pose}"
            raw["methods"][name][k]["rmse_trimmed_mean_deg"] = trimmed["methods"][name][k]["rmse_trimmed_mean_deg"]
            raw["methods"][name][k]["trimmed_ci95_deg"] = trimmed["methods"][name][k]["ci95_deg"]
    raw["paired_trimmed"] = trimmed["paired"]
    raw["repeats"] = len(evs)
    raw["interval"] = (f"{100 * LEVEL:g} % percentile bootstrap of the mean over the repeats, {N_BOOT} resamples, "
                       f"seed {BOOT_SEED}; paired: mean of the per-repeat differences method - {ref} "
                       "(negative: the method is better); null with one repeat")
    return raw


def render_uncertainty(js: dict, console, poses: list[int], title: str) -> None:
    from rich.table import Table

    from .evaluate import PAPER_TABLE3
    from .stats import fmt_ci, verdict

    t = Table(title=title)
    t.add_column("method")
    for pose in poses:
        t.add_column(f"Pose {pose}\nmean [95 % CI]", justify="right")
    ref = js.get("reference")
    if ref:
        for pose in poses:
            t.add_column(f"Pose {pose}\n− {ref}", justify="right")
    for name, row in js["methods"].items():
        cells = [fmt_ci(row[f"pose{p}"]["rmse_mean_deg"], row[f"pose{p}"]["ci95_deg"]) for p in poses]
        if ref:
            pr = js["paired"].get(name)
            cells += ["(reference)" if pr is None else
                      f"{fmt_ci(pr[f'pose{p}']['diff_mean_deg'], pr[f'pose{p}']['ci95_deg'])} "
                      f"{verdict(pr[f'pose{p}']['ci95_deg'])}" for p in poses]
        t.add_row(name, *cells)
    console.print(t)
    table: dict = PAPER_TABLE3
    paper = ", ".join(f"Pose {p}: " + " / ".join(f"{m} {v[0]:.2f}" for m, v in table[p].items()) for p in poses)
    console.print(f"paper (Table III RMSE): {paper}", markup=False, highlight=False)
    console.print(js["interval"], markup=False, highlight=False)
