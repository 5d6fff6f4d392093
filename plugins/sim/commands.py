"""``pipeline scan RECIPE --out scan.ply|DIR``: one simulated (or real) scanner pass to a PLY file, or to a
folder with the cloud, the height profiles and the metadata."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from pipeline_core.errors import Issue, UserInputError
from pipeline_core.limits import seed_type


def _build(loaded, plugins, kinds, stack, seed):
    from pipeline_core.context import BackendContext

    recipe = loaded.recipe
    bctx = BackendContext(seed, loaded.recipe_dir, recipe.variant, stack, backend_params=dict(loaded.backend_params))
    out = {}
    for kind in kinds:
        if kind not in loaded.backend_params:
            continue
        ref = getattr(recipe.cell, kind)
        backend = plugins.registry.backend(kind, ref.plugin).factory(loaded.backend_params[kind], bctx)
        if hasattr(backend, "close"):
            stack.callback(backend.close)
        out[kind] = backend
    return out, bctx


@click.command("scan")
@click.argument("recipe", type=click.Path(dir_okay=False))
@click.option("--out", "out_path", type=click.Path(), required=True,
              help="a .ply file to write (mm), or a folder: scan.ply, profiles.npz, scan.json")
@click.option("--seed", type=seed_type(), default=None, help="override the recipe's seed")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="override a recipe value")
@click.option("--render", "render_path", type=click.Path(dir_okay=False), default=None,
              help="also render the simulated cell to this PNG (skipped with a notice if no offscreen GL)")
def scan_command(recipe: str, out_path: str, seed: int | None, overrides: tuple[str, ...],
                 render_path: str | None) -> None:
    """Run one scanner pass of RECIPE's cell and write the point cloud (scanner frame, mm) to OUT (a .ply
    file), or the cloud, the height profiles and the scan's metadata into the folder OUT."""
    from pipeline_core.plugins import get_plugins
    from pipeline_core.recipe import load_recipe

    from .cloud_io import write_scan_dir, write_scan_ply

    plugins = get_plugins()
    loaded = load_recipe(recipe, plugins.registry, list(overrides), check_files=False)  # runs the scanner only
    if loaded.recipe.cell.line_scanner is None:
        raise UserInputError([Issue(recipe, None, None, "cell.line_scanner",
                                    "`pipeline scan` needs a line scanner: add cell.line_scanner "
                                    "(e.g. plugin: sim_laser)")])
    seed = loaded.recipe.seed if seed is None else seed
    if render_path:
        from .render import prepare_gl

        prepare_gl()  # MUJOCO_GL must be set before MuJoCo loads
    with contextlib.ExitStack() as stack:
        # the robot first: with sim_ur5 it builds the shared world the simulated scanner looks at
        backends, bctx = _build(loaded, plugins, ("robot", "line_scanner"), stack, seed)
        scan = backends["line_scanner"].scan()
        if out_path.lower().endswith(".ply"):
            write_scan_ply(Path(out_path), scan)
        else:
            out_path = ", ".join(str(p) for p in write_scan_dir(Path(out_path), scan))
        click.echo(f"wrote {out_path}: {len(scan.points_scanner_mm)} points, "
                   f"{scan.meta.get('n_profiles', '?')} profiles, scan took {scan.meta.get('duration_s', 0):.3f} s "
                   "robot time")
        if render_path:
            from .render import render_png
            from .world import SHARED_KEY

            world = bctx.lookup(SHARED_KEY)
            msg = render_png(world, Path(render_path)) if world is not None else "render skipped: no simulated cell"
            click.echo(msg, err=msg.startswith("render skipped"))
    sys.stdout.flush()
