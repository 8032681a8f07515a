"""The benches' host-steal figure (offboard.benchmarks.host) from /proc/stat lines."""
from offboard.benchmarks.host import StealMeter, cpu_times


def _stat(path, user, idle, steal):
    path.write_text(f"cpu  {user} 0 10 {idle} 0 0 0 {steal} 0 0\ncpu0 1 2 3 4 5 6 7 8 9 10\n")


def test_steal_fraction_over_an_interval(tmp_path):
    p = tmp_path / "stat"
    _stat(p, 100, 1000, 50)
    assert cpu_times(str(p)) == (50, 100 + 10 + 1000 + 50)
    m = StealMeter(str(p)).start()
    _stat(p, 160, 1020, 70)              # +60 user, +20 idle, +20 steal: 20 of 100 ticks
    assert m.fraction() == 0.2
    assert m.line().startswith("host steal 20.0 %")


def test_no_proc_stat_is_said(tmp_path):
    m = StealMeter(str(tmp_path / "missing")).start()
    assert m.fraction() is None and "n/a" in m.line()
    p = tmp_path / "stat"
    p.write_text("intr 1 2 3\n")
    assert cpu_times(str(p)) is None


def test_this_machine():
    m = StealMeter().start()
    f = m.fraction()
    assert f is None or 0.0 <= f <= 1.0
