"""ProbeWorker and ProbePool: branches from stored snapshots are exact and backend-independent.

Hold skills with the scripted kick (``dicmap.kick: scripted``): the launch follows the shooter target that
was in force ``scripted_commit_lead_s`` (0.3 s) before the launch at ``scripted_contact_s`` (1.0 s).
"""

from __future__ import annotations

import math

import pytest

from actors.probe import (
    BranchJob,
    NominalJob,
    Plan,
    ProbePool,
    ProbeWorker,
    decision_for_lead,
    probe_plan,
)
from configs.loader import load
from configs.schema import RunConfig
from swbc.core import KeeperCommand, ShooterCommand

LEADS = (0.6, 0.4, 0.3, 0.2, 0.1)
CENTERS = (-0.85, 0.85)


@pytest.fixture(scope="module")
def cfg():
    return load(RunConfig, overrides=["env.skills.shooter=hold", "env.skills.keeper=hold", "dicmap.kick=scripted",
                                      "env.timing.max_episode_s=2.5"])


@pytest.fixture(scope="module")
def worker(cfg):
    return ProbeWorker(cfg.env, cfg.dicmap)


@pytest.fixture(scope="module")
def nominal(worker):
    return worker.run(NominalJob(0, seed=7, region=1, before_leads=LEADS, after_delays=(0.1,)))


def _switch(worker, state, y, cfg):
    return worker.run(BranchJob(("b", y), state.snapshot, Plan.constant(ShooterCommand(y)), probe_plan(cfg.dicmap)))


def test_nominal_keeps_states_at_the_leads(nominal):
    assert nominal.contacted and nominal.result.side == 1 and nominal.result.outcome == "goal"
    for lead in LEADS:
        st = nominal.before(lead)
        assert st is not None and abs(st.lead - lead) < 1e-9
        assert st.separation > 0 and st.features.ndim == 1
    after = nominal.after(0.1)
    assert after is not None and after.lead == pytest.approx(-0.1)
    assert nominal.before(0.05) is None            # not requested


def test_same_branch_twice_is_identical(worker, nominal, cfg):
    st = nominal.before(0.4)
    a = _switch(worker, st, CENTERS[0], cfg)
    _switch(worker, nominal.before(0.2), CENTERS[1], cfg)   # something else in between on the same env
    b = _switch(worker, st, CENTERS[0], cfg)
    assert a == b and a.side == 0
    assert a.digest == b.digest and a.sim_steps > 0


def test_nominal_command_reproduces_the_nominal_outcome(worker, nominal, cfg):
    res = nominal.result
    for lead in LEADS:
        st = nominal.before(lead)
        out = worker.run(BranchJob("same", st.snapshot, Plan.constant(ShooterCommand(CENTERS[1])),
                                   probe_plan(cfg.dicmap)))
        assert (out.outcome, out.side) == (res.outcome, res.side)
        assert out.crossing_y == res.crossing_y and out.t_cross == res.t_cross
        assert st.snapshot.episode.sim_steps + out.sim_steps == res.sim_steps


def test_revision_is_lost_at_the_scripted_commitment_lead(worker, nominal, cfg):
    sides = {lead: _switch(worker, nominal.before(lead), CENTERS[0], cfg).side for lead in LEADS}
    assert sides == {0.6: 0, 0.4: 0, 0.3: 0, 0.2: 1, 0.1: 1}


def test_plans_and_lead_lookup():
    plan = Plan(((0.0, ShooterCommand(-0.85)), (0.2, ShooterCommand(0.85))))
    assert plan.at(0.0).target_y == -0.85 and plan.at(0.1999999999).target_y == 0.85
    assert Plan().at(1.0) is None and Plan.constant(KeeperCommand("defer")).at(3.0).mode == "defer"
    with pytest.raises(ValueError):
        Plan(((0.2, None), (0.1, None)))
    times = [0.0, 0.1, 0.2, 0.3, 0.4]
    assert decision_for_lead(times, 0.25, 0.1, after=False) == 1            # 0.15 → nearest before contact
    assert decision_for_lead(times, 0.25, 0.0, after=False) == 2            # strictly before contact
    assert decision_for_lead(times, 0.25, 0.1, after=True) == 3
    assert decision_for_lead(times, 0.25, 0.9, after=False, tolerance=0.05) is None
    assert decision_for_lead(times, math.nan, 0.1, after=False) is None


def _jobs(nominal, cfg):
    return [BranchJob((lead, y), nominal.before(lead).snapshot, Plan.constant(ShooterCommand(y)),
                      probe_plan(cfg.dicmap)) for lead in LEADS for y in CENTERS]


def test_thread_pool_matches_in_process(worker, nominal, cfg):
    jobs = _jobs(nominal, cfg)
    ref = [worker.run(j) for j in jobs]
    with ProbePool(cfg.env, cfg.dicmap, workers=2, backend="thread") as pool:
        assert pool.map(jobs) == ref
        assert sum(s.jobs for s in pool.stats()) == len(jobs)


@pytest.mark.slow
def test_process_pool_matches_in_process(worker, nominal, cfg):
    jobs = _jobs(nominal, cfg)
    ref = [worker.run(j) for j in jobs]
    with ProbePool(cfg.env, cfg.dicmap, workers=2, backend="process") as pool:
        assert pool.map(jobs) == ref


@pytest.mark.slow
def test_ray_actor_matches_in_process(worker, nominal, cfg):
    ray = pytest.importorskip("ray")
    jobs = _jobs(nominal, cfg)
    ref = [worker.run(j) for j in jobs]
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1")
    try:
        actor = ray.remote(ProbeWorker).remote(cfg.env, cfg.dicmap)
        assert ray.get(actor.run_batch.remote(jobs)) == ref
        assert ray.get(actor.run.remote(jobs[0])) == ref[0]
        with ProbePool(cfg.env, cfg.dicmap, workers=2, backend="ray") as pool:   # uses the running Ray
            assert pool.map(jobs) == ref
    finally:
        ray.shutdown()


@pytest.mark.slow
def test_reference_skills_branch_exactly():
    """With the model-based skills: repeat branches are identical and the nominal command reproduces the
    nominal end state, in a second worker too (restore into an env that never ran it). The reference
    shooter hits on every seed it is checked on, so a missed kick here is a failure, not a skip."""
    cfg = load(RunConfig)
    worker = ProbeWorker(cfg.env, cfg.dicmap)
    ep = worker.run(NominalJob(0, seed=3, region=0, before_leads=(0.5,)))
    st = ep.before(0.5)
    assert st is not None, f"the reference shooter made no contact (outcome {ep.result.outcome})"
    probe = probe_plan(cfg.dicmap)
    same = BranchJob("same", st.snapshot, Plan.constant(ShooterCommand(CENTERS[0])), probe)
    other = BranchJob("other", st.snapshot, Plan.constant(ShooterCommand(CENTERS[1])), probe)
    a = worker.run(same)
    worker.run(other)
    assert worker.run(same) == a
    assert (a.outcome, a.side, a.t_cross) == (ep.result.outcome, ep.result.side, _none_if_nan(ep.result.t_cross))
    assert ProbeWorker(cfg.env, cfg.dicmap).run(same) == a


def _none_if_nan(v: float) -> float | None:
    return None if math.isnan(v) else float(v)
