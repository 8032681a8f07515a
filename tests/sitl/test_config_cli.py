"""Configs, the command line's config handling, signing and the import rule."""
import ast
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import ConfigError, load_config
from offboard.transport.codec import MavCodec, signing_key_from_passphrase
from plant_sitl import cli

from .harness import REPO, Harness, sitl_config


def test_configs_load_and_state_the_thrust_model():
    for name in ("sitl.yaml", "sitl-noisy.yaml"):
        cfg = load_config(REPO / "configs" / name)
        p = cfg.plant
        assert p.thrust_model.kind == "hover" and p.thrust_model.hover_thrust_norm == 0.5
        assert 4 * p.rotor_thrust_max_n / p.weight_n == pytest.approx(2.0, rel=1e-4)
        assert cfg.sitl.px4.COM_OF_LOSS_T == 1.0 and cfg.sitl.px4.MPC_THR_HOVER == 0.5
    assert load_config(REPO / "configs" / "sitl.yaml").sitl.noise.enabled is False
    assert load_config(REPO / "configs" / "sitl-noisy.yaml").sitl.noise.enabled is True


def test_bad_sitl_config_names_key_and_bound():
    with pytest.raises(ConfigError, match=r"sitl\.px4\.COM_OF_LOSS_T: must be <= 60"):
        sitl_config("sitl.px4.COM_OF_LOSS_T=99")
    with pytest.raises(ConfigError, match=r"sitl\.offboard_loss_action: must be one of"):
        sitl_config("sitl.offboard_loss_action=panic")
    with pytest.raises(ConfigError, match=r"sitl\.gcs_local_port"):
        sitl_config("sitl.gcs_local_port=14580")


def test_instance_and_set_overrides():
    a = cli.build_parser().parse_args(["--instance", "3"])
    c = cli.load(a).sitl
    assert (c.offboard_local_port, c.offboard_remote_port, c.gcs_local_port, c.gcs_remote_port,
            c.sysid) == (14583, 14543, 18573, 14550, 4)
    a = cli.build_parser().parse_args(["--set", "sitl.offboard_remote_port=15000",
                                       "--set", "sitl.gcs_local_port=19000"])
    c = cli.load(a).sitl
    assert (c.offboard_remote_port, c.gcs_local_port, c.sysid) == (15000, 19000, 1)
    assert cli.main(["--instance", "12"]) == 2
    assert cli.main(["--set", "sitl.bogus=1"]) == 2


def test_noise_is_seeded_reported_only_and_delayed():
    def run(seed):
        h = Harness(sitl_config("sitl.noise.enabled=true", f"sitl.noise.seed={seed}",
                                "sitl.noise.delay_s=0.02"), keep={"LOCAL_POSITION_NED", "ATTITUDE"})
        h.run(3.0)
        return h, np.array([(m.msg.x, m.msg.y, m.msg.z) for m in h.of("LOCAL_POSITION_NED")])
    h1, p1 = run(1)
    _, p1b = run(1)
    _, p2 = run(2)
    np.testing.assert_array_equal(p1, p1b)                  # same seed, same telemetry
    assert not np.array_equal(p1, p2)
    std = p1.std(axis=0)
    np.testing.assert_allclose(std, [0.02, 0.02, 0.03], rtol=0.3)
    assert h1.srv.vehicle.x[:3] == (0.0, 0.0, 0.0)          # the truth is untouched
    assert h1.srv.telemetry.delay_steps == 20


def test_signing_required_drops_unsigned_except_radio_status():
    key = signing_key_from_passphrase("sitl-test")
    h = Harness()
    srv = h.srv
    srv.links["offboard"].codec.setup_signing(key, now_us=1_700_000_000_000_000, require_signing=True)
    h.run(0.5)
    # unsigned PING: dropped and counted
    h.send(h.mav.ping_encode(1, 1, 0, 0))
    c = srv.links["offboard"].codec.counters
    assert c.unsigned_rejected == 1 and srv.counters["pings_answered"] == 0
    # unsigned RADIO_STATUS: accepted (PX4's exception)
    h.send(h.mav.radio_status_encode(200, 190, 50, 10, 5, 0, 0))
    assert c.unsigned_rejected == 1 and c.frames_ok == 1
    # signed PING: answered, and the answer is signed
    signed = MavCodec(245, 191)
    signed.setup_signing(key, now_us=1_700_000_000_000_000, require_signing=True)
    srv.receive("offboard", signed.encode(signed.mav.ping_encode(2, 2, 0, 0)))
    out = [b for link, b in srv.pop_out() if link == "offboard"]
    assert srv.counters["pings_answered"] == 1
    assert all(b[0] == 0xFD and b[2] & 0x01 for b in out)   # incompat flag: signed
    replies = [m for b in out for m in signed.decode(b) if m.get_type() == "PING"]
    assert replies and replies[0].target_system == 245


from tests.test_import_rules import PLANT_ALLOWED as ALLOWED  # noqa: E402  (one list of the rule)


def test_plant_sitl_imports_only_what_the_rule_allows():
    for path in (REPO / "plant_sitl").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for n in names:
                if n == "offboard" or n.startswith("offboard."):
                    assert n.startswith(ALLOWED), f"{path.name} imports {n}"
