"""The same seeds give the same replays whatever runs them: in process, loky, threads, Dask."""

from __future__ import annotations

import numpy as np
import pytest
from distributed import Client, LocalCluster

from tacticli.errors import InputError
from tacticli.parallel import run, runner
from tacticli.replay import prepare_coopt, replay_coopt, replay_identify
from tests.test_replay import coopt_table, xu_like


def _draw(seed: np.random.SeedSequence, n: int) -> list[float]:
    return np.random.default_rng(seed).random(n).tolist()


@pytest.fixture(scope="module")
def client():
    with (
        LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as lc,
        Client(lc) as c,
    ):
        yield c


@pytest.fixture(scope="module")
def coopt_data():
    return prepare_coopt(coopt_table(n=4, pairs=("p0", "p1", "p2", "good")), "kind")


def _key(res) -> list:
    return [
        (r.policy, r.seed, r.chosen, r.accuracy.tolist(), r.found_best_at, r.final_best_at)
        for r in res.runs
    ]


def test_run_keeps_task_order_and_reports_each_result():
    seeds = np.random.SeedSequence(7).spawn(6)
    tasks = [(s, 3) for s in seeds]
    seen = []
    ref = run(_draw, tasks)
    assert ref == [_draw(s, 3) for s in seeds]
    for backend, jobs in (("loky", 2), ("threading", 2)):
        seen.clear()
        assert run(_draw, tasks, jobs=jobs, backend=backend, on_result=seen.append) == ref
        assert seen == ref  # in task order, one call per run


def test_coopt_identical_on_every_backend(coopt_data, client):
    kw = {"policies": ["bayes", "systematic", "random"], "n_seeds": 3, "iterations": 5}
    ref = replay_coopt(coopt_data, **kw)
    loky = replay_coopt(coopt_data, **kw, runner=runner(jobs=2))
    dask = replay_coopt(coopt_data, **kw, runner=runner(backend="dask", scheduler=client))
    addr = replay_coopt(
        coopt_data, **kw, runner=runner(backend="dask", scheduler=client.scheduler.address)
    )
    assert _key(ref) == _key(loky) == _key(dask) == _key(addr)
    assert ref.summary == dask.summary and ref.ratios == loky.ratios


def test_identify_identical_on_dask(client):
    kw = {
        "policies": ["bayes", "random"],
        "n_seeds": 2,
        "train_session": "1",
        "correct_session": "2",
        "test_session": "3",
        "n_train": 2,
        "test_presentations": 2,
    }
    t = xu_like(test_b=-3.0)
    ref = replay_identify(t, **kw)
    got = replay_identify(t, **kw, runner=runner(backend="dask"))  # the default client
    assert [r.presentations for r in ref.runs] == [r.presentations for r in got.runs]


def test_bad_parallel_settings(monkeypatch):
    monkeypatch.setattr("tacticli.parallel.CONNECT_TIMEOUT_S", 1.0)
    with pytest.raises(InputError, match="jobs"):
        run(_draw, [], jobs=0)
    with pytest.raises(InputError, match="backend"):
        run(_draw, [], backend="mpi")
    with pytest.raises(InputError, match="--backend dask"):
        run(_draw, [], backend="loky", scheduler="tcp://127.0.0.1:1")
    with pytest.raises(InputError, match="cannot reach the Dask scheduler"):
        run(_draw, [(np.random.SeedSequence(0), 1)], backend="dask", scheduler="tcp://127.0.0.1:9")
