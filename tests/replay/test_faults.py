"""The fault model's statistics without sockets, and one short loopback run of the UDP proxy."""

from __future__ import annotations

import asyncio
import math

import pytest

from offboard import cli
from offboard.faults import FaultModel, FaultSpec, UdpFaultProxy, parse_hostport, schedule
from offboard.transport.endpoint import DatagramEndpoint, free_udp_port

N = 20_000


def stream(n=N, period=0.001, size=40):
    """n distinct datagrams (their index in the first 4 bytes), one every ``period`` s."""
    return [(i * period, i.to_bytes(4, "big") + bytes(size - 4)) for i in range(n)]


def index(d: bytes) -> int:
    return int.from_bytes(d[:4], "big")


def binom_tol(p, n, k=5.0):
    return k * math.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize("p", [0.05, 0.1, 0.3])
def test_loss_rate_within_tolerance(p):
    m = FaultModel(seed=7, loss=p)
    out = schedule(m, stream())
    lost = 1 - len(out) / N
    assert abs(lost - p) < binom_tol(p, N)
    assert m.counters.dropped == N - len(out)
    assert m.counters.scheduled == len(out)


def test_no_faults_is_identity():
    sends = stream(1000)
    out = schedule(FaultModel(seed=1), sends)
    assert out == sends


def test_delay_and_jitter_keep_order_and_bounds():
    delay, jitter = 0.02, 0.005
    sends = stream(5000)
    out = schedule(FaultModel(seed=3, delay=delay, jitter=jitter), sends)
    assert [index(d) for _, d in out] == list(range(5000))          # FIFO: order kept
    lat = [t - sends[index(d)][0] for t, d in out]
    assert min(lat) >= delay - 1e-12
    # FIFO can hold a datagram behind a late one, but never by more than the jitter
    assert max(lat) <= delay + jitter + 1e-12
    assert sum(lat) / len(lat) == pytest.approx(delay + jitter / 2, abs=jitter * 0.2)


def test_reorder_lets_later_datagrams_overtake():
    p = 0.1
    m = FaultModel(seed=5, reorder=p, reorder_s=0.02)
    out = schedule(m, stream())
    order = [index(d) for _, d in out]
    assert sorted(order) == list(range(N))                            # nothing lost or added
    assert order != list(range(N))
    assert abs(m.counters.reordered / N - p) < binom_tol(p, N)
    # a held datagram arrives after the ~20 that were sent in the next 20 ms
    held = [i for i in range(N)]
    pos = {i: k for k, i in enumerate(order)}
    overtaken = [pos[i] - i for i in held]
    assert max(overtaken) >= 19


def test_duplicate_rate_and_copies_identical():
    p = 0.2
    m = FaultModel(seed=11, duplicate=p)
    out = schedule(m, stream())
    idx = [index(d) for _, d in out]
    dups = len(idx) - len(set(idx))
    assert abs(dups / N - p) < binom_tol(p, N)
    assert dups == m.counters.duplicated
    assert idx == sorted(idx)                                         # copies come together


def test_corruption_changes_bytes_by_one_bit():
    p = 0.25
    sends = stream()
    m = FaultModel(seed=13, corrupt=p)
    out = schedule(m, sends)
    changed = 0
    for (_, sent), (_, got) in zip(sends, out):
        diff = [a ^ b for a, b in zip(sent, got)]
        nbits = sum(bin(x).count("1") for x in diff)
        assert nbits in (0, 1)
        changed += nbits
    assert changed == m.counters.corrupted
    assert abs(changed / N - p) < binom_tol(p, N)


def test_determinism_per_seed_and_independence_of_seeds():
    spec = dict(loss=0.1, delay=0.01, jitter=0.004, duplicate=0.05, reorder=0.05, corrupt=0.05)
    a = schedule(FaultModel(seed=42, **spec), stream(3000))
    b = schedule(FaultModel(seed=42, **spec), stream(3000))
    c = schedule(FaultModel(seed=43, **spec), stream(3000))
    assert a == b
    assert a != c


def test_knobs_do_not_shift_each_other():
    """The same seed loses the same datagrams whatever the other knobs are."""
    lost_a = {index(d) for _, d in stream(3000)} - {index(d) for _, d in
                                                   schedule(FaultModel(seed=9, loss=0.2), stream(3000))}
    lost_b = {index(d) for _, d in stream(3000)} - {index(d) for _, d in schedule(
        FaultModel(seed=9, loss=0.2, delay=0.05, jitter=0.01, reorder=0.3), stream(3000))}
    assert lost_a == lost_b and lost_a


def test_cut_drops_everything_after_cut_at():
    m = FaultModel(seed=1, cut_at=0.5)
    out = schedule(m, stream(1000))
    assert max(index(d) for _, d in out) == 499
    assert m.counters.cut == 500
    m2 = FaultModel(seed=1)
    m2.cut_now()
    assert m2.submit(b"x", 0.0) == [] and m2.counters.cut == 1


def test_spec_parse_and_errors():
    s = FaultSpec.parse("loss=0.1,delay=0.02, jitter=0.005")
    assert (s.loss, s.delay, s.jitter, s.duplicate) == (0.1, 0.02, 0.005, 0.0)
    assert s.describe() == "loss=0.1,delay=0.02,jitter=0.005"
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        FaultSpec.parse("lost=0.1")
    with pytest.raises(ValueError, match="not a number"):
        FaultSpec.parse("loss=abc")
    with pytest.raises(ValueError, match="probability is in 0..1"):
        FaultSpec(loss=1.5)
    with pytest.raises(ValueError, match="seconds"):
        FaultSpec(delay=-0.1)
    assert parse_hostport("14540") == ("127.0.0.1", 14540)
    assert parse_hostport("0.0.0.0:1") == ("0.0.0.0", 1)
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_hostport("a:b")


def test_loopback_proxy_both_directions():
    """client -> proxy -> echo server -> proxy -> client, with 30 % loss and 5 ms delay each way."""
    async def main():
        now = asyncio.get_running_loop().time
        server_port = free_udp_port()
        got_server, got_client = [], []
        server = None

        def on_server(data, addr, t):
            got_server.append(data)
            server.sendto(b"re:" + data, addr)

        server = await DatagramEndpoint.open(("127.0.0.1", server_port), on_server, now,
                                             adopt_peer=False)
        proxy = await UdpFaultProxy(("127.0.0.1", 0), ("127.0.0.1", server_port),
                                    FaultSpec(loss=0.3, delay=0.005), seed=3).start()
        client = await DatagramEndpoint.open(("127.0.0.1", 0), lambda d, a, t: got_client.append(d),
                                             now, remote=proxy.local, adopt_peer=False)
        try:
            n = 200
            for i in range(n):
                client.sendto(i.to_bytes(4, "big"))
                await asyncio.sleep(0.0005)
            await asyncio.sleep(0.1)
        finally:
            st = proxy.snapshot()
            for ep in (client, server):
                ep.close()
            proxy.close()
        return n, got_server, got_client, st, client.local

    n, got_server, got_client, st, client_addr = asyncio.run(asyncio.wait_for(main(), 10))
    assert st.client == client_addr
    assert st.from_client == n
    assert st.up["dropped"] + st.up["scheduled"] == n
    assert len(got_server) == st.to_server == st.up["scheduled"]
    assert st.from_server == len(got_server)
    assert len(got_client) == st.to_client == st.down["scheduled"]
    assert 0.55 * n < len(got_server) < 0.85 * n           # about 70 % through
    assert 0.3 * n < len(got_client) < 0.65 * n            # about 49 % there and back
    assert all(d.startswith(b"re:") and d[3:] in set(got_server) for d in got_client)
    # the proxy's decisions are those of its seeded models: replaying them gives the same set
    expect_up = schedule(FaultModel.from_spec(FaultSpec(loss=0.3, delay=0.005), 3),
                         [(0.0, i.to_bytes(4, "big")) for i in range(n)])
    assert sorted(got_server) == sorted(d for _, d in expect_up)


def test_cli_proxy_rejects_bad_args(capsys):
    assert cli.main(["proxy", "--listen", "127.0.0.1:x", "--to", "127.0.0.1:1"]) == 2
    assert "HOST:PORT" in capsys.readouterr().err
    assert cli.main(["proxy", "--listen", "0", "--to", "1", "--loss", "2"]) == 2
    assert "0..1" in capsys.readouterr().err


def test_cli_proxy_runs_for_duration(capsys):
    assert cli.main(["proxy", "--listen", f"127.0.0.1:{free_udp_port()}",
                     "--to", f"127.0.0.1:{free_udp_port()}", "--loss", "0.1", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert "listening on 127.0.0.1:" in out and "faults loss=0.1" in out and '"from_client": 0' in out


def test_cli_proxy_exits_with_its_parent():
    """A proxy started for a demo must not outlive it (no orphans after a crash or a kill)."""
    import subprocess
    import sys
    import time
    parent = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    proxy = subprocess.Popen([sys.executable, "-m", "offboard.cli", "proxy", "--listen", "127.0.0.1:0",
                              "--to", "127.0.0.1:9", "--exit-with-parent", str(parent.pid)],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        assert proxy.poll() is None
        parent.kill()
        parent.wait(5)
        assert proxy.wait(10) == 0
    finally:
        for p in (parent, proxy):
            if p.poll() is None:
                p.kill()
