"""The trace's log times are the run's logical instants, to the nanosecond.

Independent truth: with fixed sampling T = 3.7 ms the k-th sample is at exactly k·3,700,000
ns; a float seconds value truncated to ns would put some a nanosecond early."""

from __future__ import annotations

import textwrap

from mcap.reader import make_reader

from cosim.run import run_experiment
from cosim.scenario.loading import parse_experiment


def test_loop_messages_are_logged_at_their_instant(tmp_path):
    text = textwrap.dedent("""\
        name: trace_time
        duration: 8
        network: {kind: ideal}
        trace: {level: signals}
        loops:
          - name: joint
            plant: {fmu: robot_joint}
            controller: {fmu: pi_controller}
            sampling: {policy: fixed, period: 0.0037}
        """)
    exp, _ = parse_experiment(text)
    run_experiment(exp, tmp_path / "run", progress=False, plots=False)
    with open(tmp_path / "run" / "trace.mcap", "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/loops/joint"])]
    assert len(times) == 2163
    assert [t % 3_700_000 for t in times] == [0] * len(times)
