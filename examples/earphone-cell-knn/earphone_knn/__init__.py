"""Example plugin: hooks only; the work is in :mod:`earphone_knn.stage`."""

from pipeline_core import hookimpl


@hookimpl
def pipeline_register_stages(register):
    from .stage import KnnParams, KnnStage

    register.stage(
        "regressor",
        "knn_theta",
        factory=KnnStage,
        params=KnnParams,
        produces={"theta_model"},
        description="k-nearest-neighbour theta regressor (example third-party plugin)",
    )
