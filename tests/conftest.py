import pytest

from tests.service_helpers import Cluster


@pytest.fixture
def cluster(tmp_path, request):
    """A coordinator and workers as real processes on loopback; logs are shown if the test fails."""
    c = Cluster(tmp_path)
    yield c
    c.close()
    if request.node.rep_call.failed if hasattr(request.node, "rep_call") else False:
        print(c.logs())


def pytest_collection_modifyitems(items):
    """A test that takes the ``cluster`` fixture runs real processes: it is marked ``cluster``."""
    for item in items:
        if "cluster" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.cluster)


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)
