"""formation_ros.shared.once: a conversion of a message a pod's shared reader hands to every node, made once."""

import pytest

from formation_core.errors import BadMessage
from formation_ros import shared

pytestmark = pytest.mark.unit


class _Msg:
    def __init__(self, value):
        self.value = value


@pytest.fixture
def calls():
    made = []

    def convert(msg, scale):
        made.append(msg)
        if msg.value is None:
            raise BadMessage("no value")
        return [msg.value * scale]

    yield made, convert


def test_without_shared_readers_every_call_converts(calls):
    made, convert = calls
    msg = _Msg(2)
    assert shared.once(None, convert, msg, 3) == shared.once(None, convert, msg, 3) == [6]
    assert len(made) == 2


def test_in_a_pod_the_readers_of_one_message_share_one_conversion_and_each_gets_its_error(calls):
    made, convert = calls
    hub = shared.SharedSubscriptions("test", make_node=None)
    msg, other = _Msg(2), _Msg(2)
    first = shared.once(hub, convert, msg, 3)
    assert shared.once(hub, convert, msg, 3) is first and made == [msg]
    assert shared.once(hub, convert, other, 3) == [6] and made == [msg, other]  # another sample: converted again
    assert shared.once(hub, convert, msg, 4) == [8]  # other arguments: another conversion
    assert shared.once(shared.SharedSubscriptions("other pod", make_node=None), convert, msg, 3) == [6]
    assert made.count(msg) == 3  # each pod its own
    bad = _Msg(None)
    for _ in range(3):  # every node counts its own drop
        with pytest.raises(BadMessage, match="no value"):
            shared.once(hub, convert, bad, 3)
    assert made.count(bad) == 1


def test_only_the_last_few_conversions_are_kept(calls):
    made, convert = calls
    hub = shared.SharedSubscriptions("test", make_node=None)
    msgs = [_Msg(k) for k in range(shared.ONCE_KEEP + 5)]
    for m in msgs:
        shared.once(hub, convert, m, 1)
    assert len(hub.conversions) == shared.ONCE_KEEP
    shared.once(hub, convert, msgs[0], 1)  # fell out: converted again
    assert made.count(msgs[0]) == 2
