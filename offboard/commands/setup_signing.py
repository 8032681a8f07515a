"""offboard setup-signing: install the signing key on a vehicle with SETUP_SIGNING (refused
while the vehicle is armed), then confirm that it signs with it."""

from __future__ import annotations

NAME = "setup-signing"
HELP = "install a MAVLink 2 signing key on a (disarmed) vehicle with SETUP_SIGNING and confirm it"

import asyncio
import os
import sys


def add_arguments(p) -> None:
    p.add_argument("--connect", default="udpin:127.0.0.1:14540",
                   help="connection URL (as offboard run; default udpin:127.0.0.1:14540)")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="passphrase file (or $MAVLINK_SIGNING_KEY_FILE); its SHA-256 is the key")
    p.add_argument("--target-system", type=int, default=0, help="vehicle system id (0 = first heard)")
    p.add_argument("--timeout", type=float, default=10.0, help="wait this long for a heartbeat")
    p.add_argument("--verify-timeout", type=float, default=3.0,
                   help="wait this long for a heartbeat signed with the key")


def run(args) -> int:
    from ..daemon_io import UrlError, parse_url, run_core
    from ..signing import SigningInstaller
    from ..transport.clock import MonotonicClock
    from ..transport.codec import read_signing_key_file
    path = args.signing_key or os.environ.get("MAVLINK_SIGNING_KEY_FILE")
    if not path:
        print("offboard setup-signing: give --signing-key FILE (or $MAVLINK_SIGNING_KEY_FILE)",
              file=sys.stderr)
        return 2
    try:
        key = read_signing_key_file(path)
        url = parse_url(args.connect)
    except (OSError, ValueError, UrlError) as exc:
        print(f"offboard setup-signing: {exc}", file=sys.stderr)
        return 2
    clock = MonotonicClock()
    inst = SigningInstaller(key, now_us=clock.wall_us(), target_system=args.target_system,
                            heartbeat_timeout_s=args.timeout, verify_timeout_s=args.verify_timeout)
    code = asyncio.run(run_core(inst, url, clock=clock))
    print(f"offboard setup-signing: {inst.reason}", file=sys.stdout if code == 0 else sys.stderr)
    return int(code)
