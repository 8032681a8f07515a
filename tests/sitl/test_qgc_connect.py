"""What QGroundControl asks a PX4 when it connects (its initial-connect sequence: the
autopilot's version and capabilities, the protocol version, component information, the
parameters, then mission, geofence and rally lists, plus HOME_POSITION), on the GCS link, and
what the SITL answers; the README's QGroundControl paragraph quotes these answers. QGC is not
installable here, so the requests are made as QGC makes them, sans-I/O."""

from tests.sitl.harness import Harness

GCS = "gcs"


def _ask(h, msg, types):
    before = {t: len(h.of(t, GCS)) for t in types}
    h.send(msg, link=GCS)
    h.run(h.t + 0.3)
    return {t: len(h.of(t, GCS)) - before[t] for t in types}


def _ack(h):
    a = h.of("COMMAND_ACK", GCS)[-1].msg
    return a.command, a.result


def test_the_sitl_answers_qgroundcontrols_connect_time_requests():
    # GIVEN the SITL, and a ground station heard on the GCS link
    h = Harness()
    g = h.cli[GCS].mav
    h.run(1.0)
    h.send(g.heartbeat_encode(6, 8, 0, 0, 0), link=GCS)
    h.run(h.t + 0.5)
    # WHEN QGC asks for AUTOPILOT_VERSION, both ways it does THEN it is sent, ACCEPTED
    assert _ask(h, g.command_long_encode(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0),
                ["AUTOPILOT_VERSION"]) == {"AUTOPILOT_VERSION": 1}
    assert _ack(h) == (512, 0)
    assert _ask(h, g.command_long_encode(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0),
                ["AUTOPILOT_VERSION"]) == {"AUTOPILOT_VERSION": 1}
    assert _ack(h) == (520, 0)
    # PROTOCOL_VERSION and COMPONENT_INFORMATION are refused (QGC then goes on with the
    # MAVLink 2 it saw in the heartbeat and with its own PX4 parameter metadata)
    _ask(h, g.command_long_encode(1, 1, 512, 0, 300, 0, 0, 0, 0, 0, 0), [])
    assert _ack(h) == (512, 2)
    _ask(h, g.command_long_encode(1, 1, 519, 0, 1, 0, 0, 0, 0, 0, 0), [])
    assert _ack(h) == (519, 3)
    _ask(h, g.command_long_encode(1, 1, 512, 0, 395, 0, 0, 0, 0, 0, 0), [])
    assert _ack(h) == (512, 2)
    # HOME_POSITION on request
    assert _ask(h, g.command_long_encode(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0),
                ["HOME_POSITION"]) == {"HOME_POSITION": 1}
    # the whole parameter set, _HASH_CHECK first
    got = _ask(h, g.param_request_list_encode(1, 1), ["PARAM_VALUE"])
    assert got["PARAM_VALUE"] > 900
    # mission, geofence and rally lists: a count each (0: nothing uploaded)
    for mission_type in (0, 1, 2):
        assert _ask(h, g.mission_request_list_encode(1, 1, mission_type),
                    ["MISSION_COUNT"]) == {"MISSION_COUNT": 1}
        m = h.of("MISSION_COUNT", GCS)[-1].msg
        assert (m.mission_type, m.count) == (mission_type, 0)
