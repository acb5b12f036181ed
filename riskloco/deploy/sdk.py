"""The DDS boundary: Unitree's Go2 messages (``unitree_sdk2py``) over Eclipse Cyclone DDS.

Everything that touches the SDK or the DDS binding lives here, so the rest of
``riskloco.deploy`` works on numpy arrays in SDK joint order (FR, FL, RR, RL). Both packages
come with the ``robot`` extra (``make robot-deps``; see docs/deploy.md); without them
:func:`require` raises an ImportError that says how to install them.

Topics (the Go2's low-level interface, the same names and types on the robot and on
``riskloco sim-bridge``):

* ``rt/lowstate`` (``unitree_go`` ``LowState_``): robot / bridge, 500 Hz;
* ``rt/sportmodestate`` (``SportModeState_``): the robot while its sport mode runs (not
  once it is released); the bridge with ``--sport-mode NAME`` or ``--sport-state``;
* ``rt/wirelesscontroller`` (``WirelessController_``): the robot's remote (whether it is
  published in low-level mode is not verified: only a fallback here);
* ``rt/lowcmd`` (``LowCmd_``): riskloco deploy;
* ``rt/api/motion_switcher/request`` and ``.../response`` (``unitree_api`` ``Request_`` /
  ``Response_``): the motion switcher's RPC (deploy asks, the robot or the bridge answers);
  ``rt/api/sport/request`` / ``.../response``: the sport service's (``StandDown``);
* ``rt/sim/remote`` (``WirelessController_``): the bridge's simulated remote, which it copies
  into ``LowState_.wireless_remote`` (tests and rehearsals publish it; never on a robot).

Unitree's RPC (``unitree_sdk2py.rpc``): a ``Request_`` on ``rt/api/<service>/request`` carries
an identity (an id unique to the call, the API id), a lease and a policy, and a JSON parameter;
the service answers on ``rt/api/<service>/response`` with the same identity, a status code
(0: done) and JSON data. :class:`RpcClient` and :class:`RpcServer` speak it on this module's
participant (the SDK's own client needs its one-per-process ``ChannelFactory`` and DDS
listeners); the bridge's server is checked against the SDK's ``MotionSwitcherClient`` in the
tests. The motion switcher's ``CheckMode`` answers ``{"form": ..., "name": ...}``; ``name`` is
the built-in controller that owns the motors (``normal``, ``ai``, ``advanced``, ...) and empty
once it is released.

The remote: ``LowState_.wireless_remote`` holds the remote's 40 raw bytes (Unitree's
``xRockerBtnDataStruct``: ``head[2]``, a 16-bit key field, then little-endian floats ``lx``,
``rx``, ``ry``, ``L2``, ``ly``, then 16 idle bytes); :func:`parse_wireless_remote` reads it.

The code is cut along its seams, every name re-exported here (import from this module):
:mod:`riskloco.deploy.dds` (the topics, :func:`require`, the participant, the reader threads,
the scheduler), :mod:`riskloco.deploy.messages` (``LowState_`` / ``LowCmd_`` as arrays, the
command check, the remote's bytes) and :mod:`riskloco.deploy.rpc` (Unitree's RPC, the motion
switcher).

The participant is made with Cyclone's own API (as the SDK's ``ChannelFactory`` does, with the
same interface configuration but without its trace file and one-per-process singleton), so a
process can join any domain on any interface, and tests can give each run its own domain.
"""

from riskloco.deploy.dds import (
    MAX_DOMAIN_ID,
    TOPIC_JOYSTICK,
    TOPIC_LOWCMD,
    TOPIC_LOWSTATE,
    TOPIC_SIM_REMOTE,
    TOPIC_SPORTSTATE,
    LatestReader,
    Participant,
    available,
    require,
    set_realtime_priority,
)
from riskloco.deploy.messages import (
    HEAD,
    LEVEL_LOW,
    MODE_OFF,
    MODE_SERVO,
    POS_STOP,
    REMOTE_KEYS,
    REMOTE_SIZE,
    VEL_STOP,
    Go2State,
    RemoteState,
    check_lowcmd,
    fill_lowcmd,
    lowcmd_arrays,
    lowstate_to_state,
    new_joystick,
    new_lowcmd,
    new_lowstate,
    new_sportstate,
    pack_wireless_remote,
    parse_wireless_remote,
)
from riskloco.deploy.rpc import (
    API_CHECK_MODE,
    API_RELEASE_MODE,
    API_SELECT_MODE,
    API_SPORT_STAND_DOWN,
    API_VERSION_ID,
    RPC_ERR_API_NOT_IMPLEMENTED,
    SERVICE_MOTION_SWITCHER,
    SERVICE_SPORT,
    MotionSwitcher,
    RpcClient,
    RpcServer,
    RpcTimeout,
)

__all__ = [
    "TOPIC_LOWSTATE",
    "TOPIC_LOWCMD",
    "TOPIC_SPORTSTATE",
    "TOPIC_JOYSTICK",
    "TOPIC_SIM_REMOTE",
    "SERVICE_MOTION_SWITCHER",
    "SERVICE_SPORT",
    "API_CHECK_MODE",
    "API_SELECT_MODE",
    "API_RELEASE_MODE",
    "API_SPORT_STAND_DOWN",
    "API_VERSION_ID",
    "RPC_ERR_API_NOT_IMPLEMENTED",
    "REMOTE_KEYS",
    "RemoteState",
    "parse_wireless_remote",
    "pack_wireless_remote",
    "RpcTimeout",
    "RpcClient",
    "RpcServer",
    "MotionSwitcher",
    "check_lowcmd",
    "HEAD",
    "LEVEL_LOW",
    "MODE_SERVO",
    "MODE_OFF",
    "POS_STOP",
    "VEL_STOP",
    "MAX_DOMAIN_ID",
    "available",
    "set_realtime_priority",
    "require",
    "Participant",
    "LatestReader",
    "Go2State",
    "lowstate_to_state",
    "new_lowcmd",
    "fill_lowcmd",
    "lowcmd_arrays",
    "new_lowstate",
    "new_sportstate",
    "new_joystick",
    "REMOTE_SIZE",
]
