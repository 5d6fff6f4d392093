"""The poses and result handshakes with the line (docs/register_map.md), through ``PlcLink`` only."""

from __future__ import annotations

from typing import Any

from pydantic import Field

from pipeline_core.errors import InfrastructureError, PipelineError, SafetyStop, StageFailed
from pipeline_core.params import StrictModel
from pipeline_core.transforms import T_to_pose

#: ``result_code`` of a completed cycle that failed (stage failure or protective stop)
RESULT_FAILED = 1
#: ``result_code`` of a job whose cycle was aborted (docs/register_map.md: 65535, the run ended with an error)
RESULT_ABORTED = 0xFFFF


class PublishParams(StrictModel):
    timeout_s: float = Field(1.0, gt=0, le=600, description="wait for the robot side's pose_ack at most this long")


class PublishStage:
    def __init__(self, params: PublishParams):
        self.p = params

    def run(self, ctx: Any) -> None:
        poses = ctx.artifacts["poses"]
        # PlcLink.send_poses takes mm and rad (the registers carry 0.1 mm and mrad, docs/register_map.md)
        payload = {label: T_to_pose(m.T_base_part) for label, m in poses.matches.items()}
        ctx.plc.send_poses(int(ctx.artifacts["job"]), payload, self.p.timeout_s)
        ctx.state.extra.setdefault("line", {})["poses_sent"] = sorted(payload)


def make_publish(params: PublishParams, ctx: Any) -> PublishStage:
    return PublishStage(params)


def report_result(ctx: Any, success: bool, error: BaseException | None) -> None:
    """Tell the master PLC how the job's cycle ended, for a recipe that assembles as for one that only scans:
    a completed cycle its outcome (success, code 0, or a failed cycle: a stage failure or protective stop,
    ``RESULT_FAILED``); one ended by a signal or an unexpected exception ``RESULT_ABORTED``, best effort (a
    failure is recorded, the run keeps its own error). A fault (``PipelineError``: maybe the link itself) is
    left to the link's close, which reports the job as ABORTED (65535)."""
    plc = ctx.plc
    if plc is None or "job" not in ctx.artifacts:
        return
    if isinstance(error, PipelineError) and not isinstance(error, (StageFailed, SafetyStop)):
        return
    job = int(ctx.artifacts["job"])
    line = ctx.state.extra.setdefault("line", {})
    if error is not None and not isinstance(error, (StageFailed, SafetyStop)):
        try:
            plc.report_result(job, False, RESULT_ABORTED)
        except Exception as exc:  # noqa: BLE001 - the run ends with its own error; this one is reported
            line["result_reported"] = {"job": job, "success": False, "code": RESULT_ABORTED,
                                       "error": f"{type(exc).__name__}: {exc}"}
            return
        line["result_reported"] = {"job": job, "success": False, "code": RESULT_ABORTED}
        return
    try:
        plc.report_result(job, bool(success), 0 if success else RESULT_FAILED)
    except PipelineError:
        raise
    except Exception as exc:
        raise InfrastructureError(f"PLC report_result for job {job} failed: {exc}") from exc
    line["result_reported"] = {"job": job, "success": bool(success)}
