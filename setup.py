"""Package discovery only; all metadata is in pyproject.toml.

`plugins/` is installed under the distinct import name `earphone_plugins` so it never
collides with another distribution's top-level `plugins` package.
"""

from setuptools import find_packages, setup

core = ["pipeline_core", *(f"pipeline_core.{p}" for p in find_packages("pipeline_core"))]
builtin = ["earphone_plugins", *(f"earphone_plugins.{p}" for p in find_packages("plugins"))]

setup(
    packages=core + builtin,
    package_dir={"pipeline_core": "pipeline_core", "earphone_plugins": "plugins"},
)
