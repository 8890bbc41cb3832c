"""A lockstep pod's agents compute their commands together (uav_agent.node.CommandBatch): what each is filled
with is its own command, computed alone, whatever happens between the ask and the fill."""

import math

import numpy as np
import pytest

from formation_core import scenario as S
from formation_core.consensus import AgentCore
from formation_ros import conversions as cv

pytestmark = pytest.mark.unit


class _Link:
    """The one thing a CommandBatch asks of its pod transport: to run its fill before the pod takes the messages."""

    def __init__(self):
        self.before, self.helpers = [], {}

    def before_send(self, fn):
        self.before.append(fn)

    def send(self):
        while self.before:
            self.before.pop(0)()


def test_every_command_a_pod_s_agents_post_is_filled_with_their_own_before_it_is_sent():
    from uav_agent.node import command_batch

    sc = S.load("paper")
    ref = sc.reference()
    link = _Link()
    batch = command_batch(link)
    assert command_batch(link) is batch  # one per pod
    rng = np.random.default_rng(3)
    t = 61.0
    s = ref.sample(t)
    states = {u: np.array([*(s.centre + s.slots[k] + rng.normal(size=2)), 0.3, 2.0, 0.1])
              for k, u in enumerate(ref.ids)}
    agents = {u: AgentCore(u, sc.receive_from[u], ref, sc.gains, sc.vehicle) for u in ref.ids}
    agents[6].leave()  # departing: its own command, at once
    delayed = {2: {1: t - 0.1, 4: t}}  # a neighbour's sample a step older: at once
    expect, posted = {}, {}
    for u, agent in agents.items():
        times = delayed.get(u)
        expect[u] = agent.command(t, states, times)
        posted[u] = cv.Command(u, t)  # unfilled: NaN
        assert math.isnan(posted[u].v_c)
        batch.ask(agent, t, states, times, posted[u])
    assert link.before == [batch.fill]  # asked once for the whole step
    agents[1].set_neighbours([4, 5], epoch=1)  # a new row adopted before the pod sends: the step's command stands
    link.send()
    for u, value in posted.items():
        got = cv.command_of(cv.command_msg_of(value))
        assert all(math.isfinite(x) for x in got)
        assert np.array_equal(got, expect[u]), u
    assert batch.asked == [] and link.before == []
