"""A third-party θ method defined inside the test suite, packaged as an outside plugin is: hooks only
here, the work in :mod:`.method`. Registered through ``load_plugins(extra=[("thirdparty", theta_plugin)])``.
"""

from pipeline_core import hookimpl

__provider__ = "theta-plugin 1.0"


@hookimpl(optionalhook=True)
def pipeline_register_theta_methods(register):
    from .method import BinnedParams, BinnedPredictor, fit_binned

    register.method("binned_theta", fit=fit_binned, predictor=BinnedPredictor, params=BinnedParams,
                    description="θ as the circular mean of the taught contacts in the torque direction's bin")
