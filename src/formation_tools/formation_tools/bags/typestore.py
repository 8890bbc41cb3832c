"""The ``rosbags`` typestore every bag tool uses: ROS 2 Jazzy plus the workspace's own messages.

:func:`typestore` is the store of ROS 2 Jazzy extended with every ``formation_msgs`` .msg (names in
the rosbags form ``formation_msgs/msg/FdiIndex``), read from the installed share directory, so the
definitions and their RIHS01 hashes are those the nodes were built with; other packages' types are
added on first use (:func:`ensure_type`).
"""

from __future__ import annotations

import functools
from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


def _load_msg_dir(store: Typestore, package: str) -> list[str]:
    """Register every ``<share>/<package>/msg/*.msg`` in ``store``; return the type names.  A dangling link is
    passed over: a symlink install keeps the link of a .msg file removed or renamed since."""
    msg_dir = Path(get_package_share_directory(package)) / "msg"
    types = {}
    for path in sorted(msg_dir.glob("*.msg")):
        if not path.exists():
            continue
        types.update(get_types_from_msg(path.read_text(), f"{package}/msg/{path.stem}"))
    if types:
        store.register(types)
    return sorted(types)


@functools.lru_cache(maxsize=None)
def typestore() -> Typestore:
    """The rosbags typestore of ROS 2 Jazzy plus every formation_msgs message (cached).

    The .msg files come from the installed formation_msgs share directory (ament index), so
    the definitions and their RIHS01 hashes are those the nodes were built with.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    _load_msg_dir(store, "formation_msgs")
    return store


def usable_type(store: Typestore, msgtype: str):
    """``(rclpy class, "")`` of ``msgtype`` when it can be imported here and ``store`` knows its
    definition (what a raw subscription and a schema need); else ``(None, why)``."""
    from formation_ros.conversions import message_class

    try:
        msg_class = message_class(msgtype)
    except (ImportError, AttributeError, ValueError) as exc:
        return None, f"type {msgtype} cannot be imported here ({exc})"
    if not ensure_type(store, msgtype):
        return None, f"no message definition of {msgtype} on the ament index"
    return msg_class, ""


def ensure_type(store: Typestore, msgtype: str) -> bool:
    """Make ``msgtype`` (``pkg/msg/Name``) known to ``store``, loading its package's .msg files
    from the ament index if needed. False if that is not possible."""
    if msgtype in store.fielddefs:
        return True
    package = msgtype.split("/", 1)[0]
    try:
        _load_msg_dir(store, package)
    except Exception:  # package not installed, or a .msg rosbags cannot parse
        return False
    return msgtype in store.fielddefs


def store_from_bag(conn: Connection) -> Typestore:
    """A typestore built from the message definition embedded in the bag for ``conn``."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store


def message_definition(store: Typestore, msgtype: str) -> str:
    """The ``ros2msg`` definition of ``msgtype`` with its dependencies (``===...`` / ``MSG: pkg/Name``
    sections): what the ``rosbags`` writer puts in a bag's MCAP schema for the type (it makes the same
    call), and what the Foxglove bridge advertises, so a layout made on one works on the other."""
    return store.generate_msgdef(msgtype, ros_version=2)[0]
