"""Sweep summary: a table, summary.json and a self-contained summary.html with plots."""

from __future__ import annotations

import base64
import html
import io
import json
import os
import shlex
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pipeline_core.files import write_atomic


def _num(v: str) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


def _quantiles(values: list[float | None]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None])
    pct = (lambda q: float(np.percentile(v, q)) if len(v) else None)
    return {"p50": pct(50), "p95": pct(95), "min": float(v.min()) if len(v) else None,
            "max": float(v.max()) if len(v) else None}


def summarize(rows: list[dict[str, str]], param_keys: list[str],
              metrics: dict[str, str] | None = None) -> dict[str, Any]:
    """Success rate, failures by phase, and each declared metric's quantiles over the successful trials
    (``metrics``: name -> which way is better, as declared)."""
    n = len(rows)
    ok = [r for r in rows if r["success"] == "True"]
    failures = Counter(f"{r['failure_phase'] or '?'}: {r['failure_reason'].split(':')[0][:60]}"
                       for r in rows if r["success"] != "True")
    names = list(metrics or {"cycle_time_s": "lower"})
    per_metric = {name: {**_quantiles([_num(r.get(name, "")) for r in ok]), "better": (metrics or {}).get(name)}
                  for name in names}
    ct = per_metric.get("cycle_time_s") or _quantiles([])
    return {
        "trials": n,
        "success_rate": len(ok) / n if n else None,
        "cycle_time_s": {"p50": ct["p50"], "p95": ct["p95"], "max": ct["max"]},
        "metrics": per_metric,
        "failures": dict(failures.most_common()),
        "varied": param_keys,
    }


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode()


def _failed_item(r: dict[str, str], here: Path) -> str:
    """A failed trial: its reason, the command that reruns it and, when its run folder was kept
    (``--keep-runs``), links to its report and the command that replays its recording."""
    item = (f"<li>trial {r['trial']}: {html.escape(r['failure_reason'])}<br>"
            f"run again: <code>{html.escape(r['replay'])}</code>")
    run_dir = Path(r.get("run_dir") or "")
    if r.get("run_dir") and run_dir.is_dir():
        if (run_dir / "report.html").is_file():
            rel = os.path.relpath(run_dir / "report.html", here)
            item += f"<br>report: <a href='{html.escape(rel)}'>{html.escape(rel)}</a>"
        if (run_dir / "run.rrd").is_file():
            item += f"<br>replay: <code>rerun {html.escape(shlex.quote(str(run_dir / 'run.rrd')))}</code>"
    return item + "</li>"


def write_html(path: Path, title: str, rows: list[dict[str, str]], summary: dict, param_keys: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    images = []
    succ = np.array([r["success"] == "True" for r in rows], dtype=float)
    for key in param_keys:
        vals = [_num(r[key]) for r in rows]
        fig, ax = plt.subplots(figsize=(5, 3))
        if all(v is not None for v in vals) and len(set(vals)) > 6:
            v = np.array(vals)
            edges = np.linspace(v.min(), v.max(), 11)
            idx = np.clip(np.digitize(v, edges) - 1, 0, 9)
            rate = [succ[idx == b].mean() if np.any(idx == b) else np.nan for b in range(10)]
            ax.plot(0.5 * (edges[1:] + edges[:-1]), rate, "o-")
        else:
            cats = sorted({r[key] for r in rows})
            ax.bar(cats, [succ[[r[key] == c for r in rows]].mean() for c in cats])
        ax.set_xlabel(key)
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.05, 1.05)
        images.append((f"success rate against {key}", _png(fig)))
        plt.close(fig)
    ct = [x for x in (_num(r["cycle_time_s"]) for r in rows if r["success"] == "True") if x is not None]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.hist(ct, bins=30)
    ax.set_xlabel("cycle time (s, robot time)")
    ax.set_ylabel("trials")
    images.append(("cycle-time histogram", _png(fig)))
    plt.close(fig)
    if summary["failures"]:
        fig, ax = plt.subplots(figsize=(6, 0.4 * len(summary["failures"]) + 1))
        ax.barh(list(summary["failures"]), list(summary["failures"].values()))
        ax.set_xlabel("trials")
        images.append(("failure breakdown", _png(fig)))
        plt.close(fig)
    body = [f"<h1>{html.escape(title)}</h1>", "<pre>" + html.escape(json.dumps(summary, indent=2)) + "</pre>"]
    body += [f"<h2>{html.escape(t)}</h2><img src='data:image/png;base64,{b}'>" for t, b in images]
    failed = [r for r in rows if r["success"] != "True"][:50]
    if failed:
        body.append("<h2>failed trials (replay commands)</h2><ul>")
        body += [_failed_item(r, Path(path).parent) for r in failed]
        body.append("</ul>")
    write_atomic(path, "<!doctype html><meta charset='utf-8'><title>" + html.escape(title) + "</title>"
                 + "\n".join(body) + "\n")
