"""The consensus law of Eq. 13 for one agent."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation_core.consensus import AgentCore, Gains, consensus_mu, tracking_errors
from formation_core.dynamics import VehicleParams
from formation_core.graph import laplacian
from formation_core.reference import FormationReference, Turn

pytestmark = pytest.mark.unit
SLOTS = {1: (0.0, 5.0), 2: (-5.0, 0.0), 3: (5.0, 0.0)}
REF = FormationReference(SLOTS, [Turn(10.0, math.pi / 2, 0.2)], 2.0)
G = Gains(2.0, 1.0, 1.0)
VEH = VehicleParams()


def on_slot_states(t):
    """States whose output points and velocities are exactly on the reference at t."""
    s = REF.sample(t)
    out = {}
    for k, u in enumerate(REF.ids):
        vel = s.velocity + s.slots_d[k]
        psi = math.atan2(vel[1], vel[0])
        speed = float(np.linalg.norm(vel))
        pos = s.centre + s.slots[k] - VEH.d_m * np.array([math.cos(psi), math.sin(psi)])
        out[u] = np.array([pos[0], pos[1], psi, speed, 0.0])
    return out


def test_on_the_reference_mu_is_the_feedforward_acceleration():
    t = 5.0  # straight flight: r_iF'' + v_F^d' = 0 and every e = 0
    states = on_slot_states(t)
    order = [1, 2, 3]
    e, ed, acc = tracking_errors(order, np.array([states[u] for u in order]), REF.sample(t), VEH.d_m)
    assert np.allclose(e, 0, atol=1e-12) and np.allclose(ed, 0, atol=1e-12)
    mu = consensus_mu(e, ed, acc, laplacian({1: [2, 3], 2: [1], 3: [2]}, order), G)
    assert np.allclose(mu, acc)


@given(st.lists(st.floats(-3, 3), min_size=12, max_size=12))
def test_mu_is_eq_13_term_by_term(vals):
    e = np.array(vals[:6]).reshape(3, 2)
    ed = np.array(vals[6:]).reshape(3, 2)
    acc = np.zeros((3, 2))
    lap = laplacian({1: [2, 3], 2: [3], 3: []}, [1, 2, 3])
    mu = consensus_mu(e, ed, acc, lap, G)
    # agent 1 receives 2 and 3: -alpha e1' - beta e1 - sum_j [(e1 - ej) + gamma (e1' - ej')]
    expect1 = -G.alpha * ed[0] - G.beta * e[0] - sum((e[0] - e[j]) + G.gamma * (ed[0] - ed[j]) for j in (1, 2))
    assert np.allclose(mu[0], expect1)
    assert np.allclose(mu[2], -G.alpha * ed[2] - G.beta * e[2])  # no neighbours: only the reference terms


def test_an_agent_uses_only_its_own_row_and_needs_its_neighbours_states():
    agent = AgentCore(1, [2, 3], REF, G, VEH)
    states = on_slot_states(3.0)
    assert agent.needed() == (1, 2, 3)
    cmd = agent.command(3.0, states)
    assert cmd.shape == (2,) and np.all(np.isfinite(cmd))
    del states[3]
    with pytest.raises(KeyError, match=r"UAV\(s\) \[3\]"):
        agent.command(3.0, states)
    assert agent.set_neighbours([2], epoch=1) and agent.needed() == (1, 2)
    assert not agent.set_neighbours([2], epoch=1)


def test_bad_gains_and_neighbours_are_rejected():
    with pytest.raises(ValueError, match="gains.beta"):
        Gains(2.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="bad neighbour 1"):
        AgentCore(1, [1], REF, G, VEH)


@given(st.lists(st.integers(1, 7), min_size=1, max_size=8), st.integers(0, 2**32 - 1))
def test_an_agent_s_row_of_l_is_eq_10_and_the_same_to_the_bit_alone_or_with_others(sizes, seed):
    """``row_coupling`` is ``L z`` on each agent's own row, and how many agents are computed together changes
    no bit of any (a monitor recomputes the laws of all it judges in one call: fdi/conformance.py)."""
    from formation_core.consensus import row_coupling
    from formation_core.graph import laplacian_row

    rng = np.random.default_rng(seed)
    z = rng.normal(size=(sum(sizes), 2)) * rng.choice([1e-3, 1.0, 1e3], size=(sum(sizes), 2))
    together = row_coupling(z, sizes)
    start = 0
    for i, m in enumerate(sizes):
        seg = z[start:start + m]
        lap = laplacian_row(0, list(range(1, m)), list(range(m)))  # the agent first, then its receive-from set
        assert np.allclose(together[i], lap @ seg, rtol=1e-12, atol=1e-9)
        assert np.array_equal(together[i], row_coupling(seg, [m])[0])
        start += m


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 30.0))
def test_the_laws_of_many_agents_at_once_are_each_agent_s_own_command_to_the_bit(seed, t):
    from formation_core.consensus import agent_command, law_commands

    rng = np.random.default_rng(seed)
    base = on_slot_states(t)
    orders = [(1, 2, 3), (2, 1), (3,), (1, 3), (3, 1, 2)]
    stacks = [np.array([base[u] + rng.normal(scale=[1.0, 1.0, 0.3, 0.5, 0.2]) for u in o]) for o in orders]
    together = law_commands(t, orders, np.concatenate(stacks), REF, G, VEH)
    for i, (order, stack) in enumerate(zip(orders, stacks)):
        alone = agent_command(t, order, stack, REF, G, VEH)
        assert np.array_equal(together[i], alone)
        agent = AgentCore(order[0], order[1:], REF, G, VEH)
        assert np.array_equal(agent.command(t, dict(zip(order, stack))), alone)
    # Eq. 13 through Eq. 5, 6, against the dense Laplacian of the whole formation
    from formation_core.consensus import formation_commands
    lap = laplacian({1: [2, 3]}, [1, 2, 3])[:1]
    assert np.allclose(formation_commands(t, (1, 2, 3), stacks[0], lap, REF, G, VEH)[0], together[0],
                       rtol=1e-12, atol=1e-12)


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 30.0))
def test_the_agents_of_a_formation_commanded_together_are_each_one_alone_to_the_bit(seed, t):
    from formation_core.consensus import commands_together

    rng = np.random.default_rng(seed)
    states = {u: x + rng.normal(scale=[1.0, 1.0, 0.3, 0.5, 0.2]) for u, x in on_slot_states(t).items()}
    agents = [AgentCore(1, [2, 3], REF, G, VEH), AgentCore(2, [1], REF, G, VEH), AgentCore(3, [], REF, G, VEH),
              AgentCore(1, [3], REF, G, VEH)]
    agents[3].leave()  # a departing agent flies its own command
    together = commands_together(agents, t, states)
    for r, agent in enumerate(agents):
        assert np.array_equal(together[r], agent.command(t, states))
    with pytest.raises(KeyError, match="agent 1 has no state for UAV"):
        commands_together(agents[:1], t, {1: states[1]})


@given(st.integers(0, 2**32 - 1))
def test_a_pod_s_worth_of_laws_at_once_are_each_agent_s_own_command_to_the_bit(seed):
    """As many rows as a pod recomputes a step (about 150), so that no numpy loop that depends on the length of its
    arrays (a vectorised cos, sin) could give a row other bits than alone."""
    from formation_core.consensus import agent_command, law_commands

    rng = np.random.default_rng(seed)
    t = float(rng.uniform(0.0, 30.0))
    base = on_slot_states(t)
    orders = [tuple(int(u) for u in rng.permutation([1, 2, 3])[:rng.integers(1, 4)]) for _ in range(60)]
    stacks = [np.array([base[u] + rng.normal(scale=[1.0, 1.0, 0.3, 0.5, 0.2]) for u in o]) for o in orders]
    together = law_commands(t, orders, np.concatenate(stacks), REF, G, VEH)
    assert sum(len(o) for o in orders) > 60
    for i, (order, stack) in enumerate(zip(orders, stacks)):
        assert np.array_equal(together[i], agent_command(t, order, stack, REF, G, VEH))


@given(st.integers(0, 2**32 - 1), st.integers(1, 4))
def test_delayed_laws_at_once_are_each_agent_s_own_command_to_the_bit(seed, delay):
    """links.delay_steps: every neighbour sampled ``delay`` steps before the agent's time (the conformance index
    recomputes a pod's worth of such laws a step). Together (law_commands' sampled_s, laws_together mixing them
    with plain ones) each is agent_command with its sample times, to the bit; and the delay does change them."""
    from formation_core.consensus import agent_command, law_commands, laws_together

    rng = np.random.default_rng(seed)
    t = float(rng.uniform(1.0, 30.0))
    then = t - 0.05 * delay
    base = on_slot_states(t)
    orders = [tuple(int(u) for u in rng.permutation([1, 2, 3])[:rng.integers(1, 4)]) for _ in range(60)]
    stacks = [np.array([base[u] + rng.normal(scale=[1.0, 1.0, 0.3, 0.5, 0.2]) for u in o]) for o in orders]
    together = law_commands(t, orders, np.concatenate(stacks), REF, G, VEH, sampled_s=then)
    mixed = laws_together([(t, o, s, then) if i % 2 else (t, o, s) for i, (o, s) in enumerate(zip(orders, stacks))],
                          REF, G, VEH)
    changed = 0
    for i, (order, stack) in enumerate(zip(orders, stacks)):
        alone = agent_command(t, order, stack, REF, G, VEH, {u: then for u in order[1:]})
        assert np.array_equal(together[i], alone)
        plain = agent_command(t, order, stack, REF, G, VEH)
        assert np.array_equal(mixed[i], alone if i % 2 else plain)
        changed += len(order) > 1 and not np.array_equal(alone, plain)
    assert changed > 0
