"""train_iteration's accounting of a dead worker: its request's episodes are counted lost for the role that
asked, and the update trains on the answered requests only (the chaos suite kills real Ray workers, but a kill
that lands between requests costs no rollout; this checks the rollout path every time)."""

import math
from types import SimpleNamespace

from actors.workers import Lost
from league.trainer import train_iteration


class _Group:
    num_workers = 2

    def __init__(self, lose: set[int]):
        self.lose, self.requests = lose, []

    def map(self, method, reqs, split=False, progress=None):
        assert method == "collect" and split
        self.requests = list(reqs)
        return [Lost(i % 2, i, "killed") if i in self.lose else (SimpleNamespace(episodes=[]), f"payload-{i}")
                for i in range(len(reqs))]


class _Learner:
    def __init__(self):
        self.updates = []

    def call(self, name):
        return {"version": 3, "weights": {}}[name]

    def submit(self, name, payloads):
        assert name == "update"
        self.updates.append(list(payloads))
        return len(payloads)

    def result(self, n):
        return {"batches": n}


def test_a_lost_request_counts_its_episodes_for_its_role_and_the_rest_still_train():
    group = _Group(lose={1})                          # requests: initiator w0, initiator w1, responder w0, w1
    learners = {"initiator": _Learner(), "responder": _Learner()}
    out, _ = train_iteration(group, learners, {"initiator": None, "responder": None}, episodes=7, seed=(0, 2, 1))
    shares = [r.episodes for r in group.requests]
    assert shares == [4, 3, 4, 3]                      # split over the two workers, per role
    assert out["initiator"].lost == 3 and out["responder"].lost == 0
    assert learners["initiator"].updates == [["payload-0"]]
    assert learners["responder"].updates == [["payload-2", "payload-3"]]
    assert out["responder"].metrics == {"batches": 2}


def test_a_role_whose_requests_are_all_lost_is_not_updated():
    group = _Group(lose={0, 1})
    learners = {"initiator": _Learner(), "responder": _Learner()}
    out, _ = train_iteration(group, learners, {"initiator": None, "responder": None}, episodes=4, seed=(0, 2, 1))
    assert out["initiator"].lost == 4 and learners["initiator"].updates == [] and not out["initiator"].metrics


def test_self_play_episodes_train_both_learners_from_one_answer():
    """A self-play request (both live learners) is one answer whose payload each learner takes its own part
    of; losing it loses its episodes for both roles."""
    from actors.rollout import RolePart
    from actors.workers import Stored

    group = _Group(lose={5})                          # initiator w0, w1, responder w0, w1, self-play w0, w1
    learners = {"initiator": _Learner(), "responder": _Learner()}
    for role in learners:
        learners[role].call = lambda name, role=role: {"version": 3, "weights": Stored(value=role)}[name]
    out, _ = train_iteration(group, learners, {"initiator": None, "responder": None}, episodes=2, seed=(0, 2, 1),
                             self_play=5)
    sp = group.requests[4:]
    assert [r.episodes for r in sp] == [3, 2] and all(r.opponent_learns for r in sp)
    assert [r.live.role for r in sp] == ["initiator"] * 2 and sp[0].opponents.entries[0][1].role == "responder"
    assert len({r.seed for r in group.requests}) == 6                     # every request its own stream
    ups = {role: learners[role].updates[0] for role in learners}
    assert ups["initiator"][:2] == ["payload-0", "payload-1"] and ups["responder"][:2] == ["payload-2", "payload-3"]
    parts = {role: [(p.role, p.stored) for p in ups[role] if isinstance(p, RolePart)] for role in learners}
    assert parts == {"initiator": [("initiator", "payload-4")], "responder": [("responder", "payload-4")]}
    assert out["responder"].lost == 2 and out["initiator"].lost == 2       # the lost self-play answer, both
    assert out["initiator"].heads[-1] is out["responder"].heads[-1]       # the same answer, in both


def test_a_role_part_fetches_its_roles_batch():
    from actors.rollout import RolePart
    from actors.workers import Stored

    assert RolePart(Stored(value={"initiator": 1, "responder": 2}), "responder").get() == 2


def test_each_role_may_train_on_its_own_number_of_episodes():
    """``episodes`` per role (league.responder_episodes_per_iter): the initiator's requests, seeds included,
    are those of the same count for both roles; only the responder's share changes."""
    from configs.schema import LeagueConfig

    cfg = LeagueConfig(episodes_per_iter=3, responder_episodes_per_iter=8)
    assert (cfg.episodes_of("initiator"), cfg.episodes_of("responder")) == (3, 8)
    assert LeagueConfig(episodes_per_iter=3).episodes_of("responder") == 3
    runs = {}
    for episodes in (3, {"initiator": 3, "responder": 8}):
        group = _Group(lose=set())
        learners = {"initiator": _Learner(), "responder": _Learner()}
        train_iteration(group, learners, {"initiator": None, "responder": None}, episodes=episodes, seed=(0, 2, 1))
        runs[str(episodes)] = [(r.role, r.episodes, r.seed) for r in group.requests]
    same, split = runs["3"], runs[str({"initiator": 3, "responder": 8})]
    assert [x for x in split if x[0] == "initiator"] == [x for x in same if x[0] == "initiator"]
    assert [n for role, n, _ in split if role == "responder"] == [4, 4]


def test_strike_branches_go_to_the_responders_requests_only():
    """league.strike_branches: the responder's requests ask for them, the initiator's and self-play's do not
    (a self-play request is the initiator's; branching it would replay the shooter's learner too)."""
    from actors.workers import Stored

    group = _Group(lose=set())
    learners = {"initiator": _Learner(), "responder": _Learner()}
    for role in learners:
        learners[role].call = lambda name, role=role: {"version": 3, "weights": Stored(value=role)}[name]
    train_iteration(group, learners, {"initiator": None, "responder": None}, episodes=2, seed=(0, 2, 1),
                    self_play=2, strike_branches=3)
    assert [(r.role, r.opponent_learns, r.strike_branches) for r in group.requests] == [
        ("initiator", False, 0), ("initiator", False, 0), ("responder", False, 3), ("responder", False, 3),
        ("initiator", True, 0), ("initiator", True, 0)]


def test_scripted_share_spreads_the_responders_opponents_over_the_scripted_initiators():
    """league.scripted_share: that share of the responder's training opponents are the scripted initiators
    (evenly), the rest the meta-strategy's members in their proportions; the feint switches at the decision
    computed from a nominal episode's contact time. Share 0 leaves the meta-strategy's mixture as it is."""
    import dataclasses

    import numpy as np

    from actors.rollout import Mixture, PolicyRef
    from actors.workers import Stored
    from configs.schema import LeagueConfig, RunConfig
    from league.trainer import LeagueTrainer

    class _Contact:
        num_workers = 1

        def map(self, method, args):
            assert method == "nominal_contact"
            return [4.47]                                  # s: a nominal episode's contact time

    members = [PolicyRef("initiator", member=m, weights=Stored(value=m)) for m in (0, 1)]
    meta = Mixture(((0.75, members[0]), (0.25, members[1])))
    league = LeagueConfig(scripted_share=0.4, scripted_initiators=("reactive", "feint"))
    cfg = dataclasses.replace(RunConfig(), league=league)
    trainer = LeagueTrainer(cfg, {}, pool=None, group=_Contact(), counters=None, learners={})
    mix = trainer.responder_opponents(meta)
    probs = {(ref.member, ref.scripted, ref.switch_decision): p for p, ref in mix.entries}
    assert probs.keys() == {(0, "", None), (1, "", None), (-1, "reactive", None), (-1, "feint", 40)}
    assert np.allclose([probs[(0, "", None)], probs[(1, "", None)], probs[(-1, "reactive", None)],
                        probs[(-1, "feint", 40)]], [0.45, 0.15, 0.2, 0.2])
    rng = np.random.default_rng(0)
    drawn = [mix.draw(rng).scripted != "" for _ in range(4000)]
    assert abs(np.mean(drawn) - 0.4) < 0.03
    plain = dataclasses.replace(cfg, league=LeagueConfig())
    assert LeagueTrainer(plain, {}, pool=None, group=_Contact(), counters=None, learners={}).responder_opponents(meta) is meta


def test_scripted_share_is_checked_on_load():
    import pytest

    from configs.loader import ConfigError
    from configs.schema import LeagueConfig

    for bad in ({"scripted_share": 1.0}, {"scripted_share": -0.1}, {"scripted_initiators": ()},
                {"scripted_initiators": ("reactive", "reactive")}):
        with pytest.raises(ConfigError):
            LeagueConfig(**bad)


def test_scripted_save_rate_reads_only_the_responders_episodes_against_scripted_shooters():
    from league.trainer import scripted_save_rate

    def ep(member, saved):
        return SimpleNamespace(initiator_member=member, saved=saved)

    own = SimpleNamespace(role="responder", episodes=[ep(-1, True), ep(-1, False), ep(-1, True), ep(2, False)])
    self_play = SimpleNamespace(role="initiator", episodes=[ep(-1, False)] * 5)   # the live shooter, not scripted
    assert scripted_save_rate([own, self_play]) == 2 / 3
    assert math.isnan(scripted_save_rate([SimpleNamespace(role="responder", episodes=[ep(0, True)])]))  # none
