"""The lifelong method's returns: what each C-Node's run brings the missions, and the choice
they make where one is clearly the best.

The measurement is pinned on steps told to the value module one by one (a run, ``k``
steps, a mission reward), the choice rule on its pure function, and the whole on a short
run whose memory must carry the returns and still conform to the shapes.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emdb_kg.config import preset
from emdb_kg.loop.agent import Agent
from emdb_kg.loop.learning import Step
from emdb_kg.loop.value import ValueConfig, clearly_best
from tests.helpers import fruit_shop_agent

TRIALS = 120
"""Trials of the whole-run test: seed 0 makes its first clearly best returns by then."""


@pytest.fixture(scope="module")
def trained() -> Agent:
    """A fruit-shop agent with returns on, after enough trials to have C-Nodes."""
    agent = fruit_shop_agent(preset("combined").replace(value=ValueConfig(returns=True)))
    agent.run(60)
    assert agent.view.cnodes, "60 trials of the fruit shop make C-Nodes"
    return agent


def _step(agent: Agent, c: int | None, *, rewarded: bool) -> Step:
    """A step that ran C-Node ``c``'s policy (its C-Node the only active one; None: no
    C-Node active) and rewarded a mission or not."""
    view = agent.view
    cnodes = np.zeros(len(view.cnodes))
    policy = agent.domain[0]
    if c is not None:
        cnodes[c] = 1.0
        policy = agent.domain[int(view.cnode_policy[c])]
    step = Step(
        before=agent.state,
        classes_before=np.zeros(len(agent.bank)),
        goals_before=np.zeros(len(view.goals)),
        cnodes_before=cnodes,
        drives_before={},
        executed=policy,
        after=agent.state,
    )
    step.drive_rewards = {"classify": rewarded}
    return step


@given(st.integers(0, 8), st.booleans())
@settings(max_examples=20, deadline=None)
def test_a_run_returns_the_discount_to_the_power_of_the_steps_to_the_mission(
    trained: Agent, k: int, rewarded: bool
) -> None:
    """A C-Node's run followed by a mission reward ``k`` steps later returns discount ** k;
    one the trial ends without a reward after returns 0; a run counts once, and the
    evidence decays by ``decay`` at the trial's end."""
    values = trained.values
    assert values is not None
    c = 0
    cnode = trained.view.cnodes[c]
    before = values.cnode_return(cnode)
    runs0, mean0 = before if before is not None else (0.0, 0.0)
    values._observe_returns(trained, _step(trained, c, rewarded=False))
    for _ in range(k - 1):
        values._observe_returns(trained, _step(trained, None, rewarded=False))
    if k:
        values._observe_returns(trained, _step(trained, None, rewarded=rewarded))
    else:  # the run's own step is rewarded: here it must be told at once
        values._running.clear()
        values._return_step = 0
        values._observe_returns(trained, _step(trained, c, rewarded=rewarded))
    values._end_returns()
    runs, mean = values.cnode_return(cnode) or (0.0, 0.0)
    cfg = values.config
    got = cfg.return_discount**k if rewarded else 0.0
    assert runs == pytest.approx((runs0 + 1.0) * cfg.decay)
    assert mean == pytest.approx((runs0 * mean0 + got) / (runs0 + 1.0))


def test_a_run_without_an_active_cnode_is_nobody_s() -> None:
    """A step whose policy no active C-Node recommends starts no run (novelty's choice of a
    policy no C-Node knows says nothing about any C-Node)."""
    agent = fruit_shop_agent(preset("combined").replace(value=ValueConfig(returns=True)))
    agent.run(30)
    values = agent.values
    assert values is not None
    values._observe_returns(agent, _step(agent, None, rewarded=True))
    assert values._running == []


_means = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8)


@given(
    _means.flatmap(
        lambda m: st.tuples(
            st.just(m),
            st.lists(st.floats(0.0, 0.3), min_size=len(m), max_size=len(m)),
            st.lists(st.integers(0, 3), min_size=len(m), max_size=len(m)),
            st.floats(0.0, 3.0),
        )
    )
)
@settings(max_examples=200, deadline=None)
def test_clearly_best_is_the_top_return_ahead_of_every_other_policy(
    case: tuple[list[float], list[float], list[int], float],
) -> None:
    """The chosen return is the highest, its lower bound above every other policy's upper
    bound; where none is chosen, the highest fails that test or has no rival policy."""
    m, e, p, margin = case
    mean, error, policies = np.array(m), np.array(e), np.array(p)
    best = clearly_best(mean, error, policies, margin)
    top = int(np.argmax(mean))
    rivals = policies != policies[top]
    ahead = bool(np.all(mean[top] - margin * error[top] > (mean + margin * error)[rivals]))
    if best is None:
        assert not rivals.any() or not ahead
    else:
        assert best == top and rivals.any() and ahead


def test_with_no_margin_a_unique_top_return_is_clearly_best() -> None:
    """Without a margin, the highest return wins as soon as another policy is behind it."""
    mean = np.array([0.2, 0.7, 0.5])
    error = np.array([0.1, 0.3, 0.2])
    assert clearly_best(mean, error, np.array([0, 1, 2]), 0.0) == 1
    assert clearly_best(mean, error, np.array([0, 1, 2]), 1.0) is None  # 0.4 < 0.7
    assert clearly_best(mean, error, np.array([1, 1, 1]), 0.0) is None  # no rival policy


def test_a_clearly_best_return_chooses_alone_and_the_run_writes_it() -> None:
    """In a lifelong run, where the returns choose, the chosen C-Node covers the state, its
    return is the highest of the covering ones, its policy is the only one active and the
    internal policies get nothing; the memory carries every C-Node's return (kind
    ``cnode`` in ``goal_values``) and conforms to the shapes."""
    agent = fruit_shop_agent(preset("lifelong"), trials=300)
    values = agent.values
    assert values is not None
    choose, activations = values.best_by_return, agent.policy_activations
    chosen: list[int] = []

    def recording(a: Agent, cnodes: np.ndarray, classes: np.ndarray) -> np.ndarray | None:
        mask = choose(a, cnodes, classes)
        if mask is not None:
            view = a.view
            c = int(np.flatnonzero(mask)[0])
            k = view.pnode_class[view.cnode_pnode]
            covering = np.flatnonzero((cnodes > a.config.activation_threshold) & (classes[k] > 0.5))
            assert c in covering
            mean = {
                int(i): (values.cnode_return(view.cnodes[i]) or (0.0, -1.0))[1] for i in covering
            }
            assert mean[c] == max(mean.values())
            chosen.append(c)
        return mask

    def checked() -> dict[str, float]:
        seen = len(chosen)
        acts = activations()
        if len(chosen) > seen:
            policy = agent.domain[int(agent.view.cnode_policy[chosen[-1]])]
            assert [n for n in agent.domain if acts[n] > 0.0] == [policy]
            assert all(acts[n] == 0.0 for n in agent.internal if n in acts)
        return acts

    values.best_by_return = recording  # type: ignore[method-assign]
    agent.policy_activations = checked  # type: ignore[method-assign]
    agent.run(TRIALS)
    assert chosen, f"{TRIALS} trials of the fruit shop make some return clearly the best"
    rows = agent.ltm.query("goal_values").values()
    cnodes = {r["item"] for r in rows if r["kind"] == "cnode"}
    assert cnodes and cnodes <= {r["cnode"] for r in agent.ltm.query("cnodes").values()}
    assert all(0.0 <= float(r["value"]) <= 1.0 for r in rows)
    assert agent.ltm.validate().conforms
