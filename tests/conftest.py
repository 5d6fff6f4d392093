import pytest

from pipeline_core.plugins import load_plugins


@pytest.fixture
def fixture_plugins():
    """Installed plugins plus the test-suite's own fixture plugin."""
    import core_fixture_plugin as f

    rec = f.Recorder()
    plugins = load_plugins(extra=[("fixture", f.FixturePlugin()), ("recorder", rec)])
    plugins.recorder = rec
    return plugins
