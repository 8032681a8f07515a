"""The SITL installs a signing key from SETUP_SIGNING as PX4 does: for every link, with the
message's initial timestamp, refused while armed, an all-zero key turning signing off."""

from offboard.transport.codec import SIGNING_EPOCH_US, signing_key_from_passphrase

from .harness import Harness

KEY = signing_key_from_passphrase("sitl key")
NOW_US = 1_765_000_000_000_000
TS = (NOW_US - SIGNING_EPOCH_US) // 10      # 10 us units since 2015, as the installer sends


def setup(h, key, target=(1, 1), ts=TS):
    h.send(h.mav.setup_signing_encode(target[0], target[1], key, ts))


def heartbeats_signed(h, link="offboard"):
    h.rx.clear()
    h.run(h.t + 2.1)
    hb = [r for r in h.rx if r.type == "HEARTBEAT" and r.link == link]
    assert hb
    return {r.msg.get_signed() for r in hb}


def test_key_installed_on_every_link_with_the_initial_timestamp():
    h = Harness()
    h.send(h.cli["gcs"].mav.heartbeat_encode(6, 8, 0, 0, 4), link="gcs")   # the GCS link talks
    assert heartbeats_signed(h) == {False}
    setup(h, KEY)
    assert h.srv.counters["signing_installed"] == 1
    for link in h.srv.links.values():
        assert link.codec.mav.signing.secret_key == KEY
        assert link.codec.mav.signing.timestamp >= TS
    # the companion verifies the signatures with the same key
    for c in h.cli.values():
        c.setup_signing(KEY, now_us=NOW_US, require_signing=True)
    assert heartbeats_signed(h) == {True}
    assert heartbeats_signed(h, "gcs") == {True}
    assert all(c.counters.unsigned_rejected == 0 for c in h.cli.values())


def test_refused_while_armed_and_for_another_system():
    h = Harness()
    setup(h, KEY, target=(7, 1))
    assert h.srv.counters["foreign_target"] >= 1 and h.srv.counters["signing_installed"] == 0
    h.srv.ap.armed = True          # as if flying: PX4 never changes the key in the air
    setup(h, KEY)
    assert h.srv.counters["signing_refused_armed"] == 1
    assert h.srv.links["offboard"].codec.mav.signing.secret_key is None


def test_all_zero_key_turns_signing_off():
    h = Harness()
    setup(h, KEY)
    setup(h, bytes(32))
    assert all(link.codec.mav.signing.secret_key is None for link in h.srv.links.values())
    assert heartbeats_signed(h) == {False}
