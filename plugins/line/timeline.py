"""The timeline of one brace as a chart: conveyor, scanner, PC and robot lanes in line time."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from pipeline_core.files import write_atomic

LANES = ("conveyor", "scanner", "pc", "robot")
COLOURS = {"conveyor": "#8c8c8c", "scanner": "#4c72b0", "pc": "#dd8452"}
#: robot phases by colour family: free motion, contact phases, release
ROBOT_COLOURS = {"pick": "#55a868", "transfer": "#8fd19e", "release": "#c7e9c0", "return": "#a1d99b", "wait": "#e5f5e0"}
CONTACT_COLOUR = "#c44e52"


def brace_to_draw(line: dict[str, Any]) -> int | None:
    """The brace the chart shows: the second one when there are several (the line in its steady state, with
    the exchange before it), else the first."""
    braces = sorted({e["brace"] for e in line["timeline"]})
    if not braces:
        return None
    return braces[1] if len(braces) > 1 else braces[0]


def draw_timeline(line: dict[str, Any], path: Path, brace: int | None = None) -> str:
    """Draw brace ``brace`` (default :func:`brace_to_draw`) of report.json's ``line`` object to ``path``
    (PNG, written atomically); returns the file name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = brace_to_draw(line) if brace is None else brace
    events = [e for e in line["timeline"] if e["brace"] == b]
    t0 = min(e["start_s"] for e in events)
    fig, ax = plt.subplots(figsize=(11, 3.2), dpi=110)
    for e in events:
        lane = LANES.index(e["lane"])
        name = e["what"].split(" ")[0]
        colour = COLOURS.get(e["lane"]) or ROBOT_COLOURS.get(name, CONTACT_COLOUR)
        width = max(e["end_s"] - e["start_s"], 1e-3)
        ax.barh(lane, width, left=e["start_s"] - t0, height=0.6, color=colour, edgecolor="white", linewidth=0.6)
        if width >= 0.09:
            ax.text(e["start_s"] - t0 + width / 2, lane, e["what"].replace(" left", "\nL").replace(" right", "\nR"),
                    ha="center", va="center", fontsize=6.5)
    ax.set_yticks(range(len(LANES)), [lane.upper() if lane == "pc" else lane for lane in LANES])
    ax.invert_yaxis()
    ax.set_xlabel("line time from the brace's exchange (s)")
    takt = line.get("takt_s")
    ax.set_title(f"brace {b}: one cycle of the line" + (f" (takt {takt:.2f} s per assembly over "
                                                         f"{line['assemblies']} assemblies)" if takt else ""),
                 fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path.name
