"""The plugin registers without importing its heavy libraries (Open3D, SciPy, PIL)."""

import subprocess
import sys


def test_registration_is_light():
    code = (
        "import sys\n"
        "from pipeline_core.plugins import load_plugins\n"
        "from pipeline_core.cli import cli\n"
        "import earphone_plugins.matching as m\n"
        "p = load_plugins()\n"
        "assert ('matcher', 'surface_match') in p.registry.stages\n"
        "p.pm.hook.pipeline_register_commands(cli=cli)\n"
        "assert 'match' in cli.commands and 'calibrate-scanner' in cli.commands\n"
        "heavy = [n for n in ('open3d', 'scipy', 'PIL') if n in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    env_code = "import os; os.environ['EARPHONE_CELL_DISABLE_PLUGIN_AUTOLOAD']='1'; " \
               "os.environ['EARPHONE_CELL_PLUGINS']='matching'\n" + code
    r = subprocess.run([sys.executable, "-c", env_code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout, r.stdout
