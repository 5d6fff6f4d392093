"""Built-in plugins of earphone-cell, installed as the import package ``earphone_plugins``.

Each sub-package is one plugin, registered through the ``earphone_cell`` entry-point group
exactly as a third-party package registers (see pyproject.toml).
"""
