"""Plugin ``learning``: the admittance gain learned from taught contacts (issue 5).

Regressor stages ``svr``, ``gpr``, ``adaboost_gpr``, ``contact_gpr`` (each loads a model file
made by ``pipeline train`` and produces ``theta_model``), and the commands ``train``,
``evaluate``, ``table3`` and ``teach``. Heavy imports (scikit-learn, scipy, matplotlib) happen
inside the implementation modules, never here.
"""

from pipeline_core import hookimpl

#: name -> description; kept here so registration needs no heavy import
STAGES = {
    "svr": "SVR (RBF) theta regressor on (sin, cos) — Table III baseline",
    "gpr": "GPR, Matern 3/2, LML hyper-parameters; std from eq. 8",
    "adaboost_gpr": "AdaBoost-based GPR (Algorithm 1), closed-form eq. 10-11 predictor",
    "contact_gpr": "physics-informed (T = p x F contact point) + outlier rejection + residual GP",
}


@hookimpl
def pipeline_register_stages(register):
    from .stages import RegressorParams, stage_factory

    for name, description in STAGES.items():
        register.stage("regressor", name, factory=stage_factory(name), params=RegressorParams,
                       produces={"theta_model"}, description=description)


@hookimpl
def pipeline_register_commands(cli):
    from .cli import evaluate_cmd, table3_cmd, teach_cmd, train_cmd

    for cmd in (train_cmd, evaluate_cmd, table3_cmd, teach_cmd):
        cli.add_command(cmd)
