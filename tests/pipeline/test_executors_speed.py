"""A local dask cluster's workers run without distributed's statistical profiler (issue 23):
it grew the workers' memory frame after frame and cost CPU per frame."""

from __future__ import annotations

import types

import pytest


@pytest.mark.parametrize("dashboard, profiled", [(False, False), (True, True)])
def test_local_cluster_workers_are_not_profiled_without_the_dashboard(monkeypatch, dashboard,
                                                                      profiled):
    dask = pytest.importorskip("dask")
    dd = pytest.importorskip("dask.distributed")
    from photoelastic.pipeline.executors import dask_executor
    seen = {}

    class FakeCluster:
        dashboard_link = ""

        def __init__(self, **kw):
            # the config the nannies hand to the worker processes they start
            seen["profile"] = dask.config.get("distributed.worker.profile.enabled")

        def close(self):
            pass

    monkeypatch.setattr(dd, "LocalCluster", FakeCluster)
    monkeypatch.setattr(dd, "Client", lambda cluster: types.SimpleNamespace(close=lambda: None))
    _, _, close = dask_executor("local", 2, 2, dashboard=dashboard)
    close()
    assert seen["profile"] is profiled
