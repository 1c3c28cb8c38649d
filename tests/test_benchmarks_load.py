"""Every benchmark verdict comes with the machine's load (issue 24, item 10): a "MISSED" on a
loaded shared machine says little without it."""

import re
from pathlib import Path

from mfg.runs.machine import load_text, with_load

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# what a verdict line prints: a target met or missed, a speed ratio, a rate or a wall time
VERDICT = re.compile(r"MISSED|speed-up|wall time|ms/step|vs baseline|vs MPE|cells/s|s/episode")


def test_with_load_appends_the_load_averages_and_cpus():
    text = with_load("batched core: MISSED")
    assert re.fullmatch(r"batched core: MISSED  \[load \d+\.\d\d/\d+\.\d\d/\d+\.\d\d on \d+"
                        r" CPUs\]", text), text
    assert load_text() in text


def test_every_benchmark_that_prints_a_verdict_prints_it_with_the_load():
    scripts = sorted(BENCHMARKS.glob("*.py"))
    judged = [p for p in scripts if VERDICT.search(p.read_text(encoding="utf-8"))]
    assert len(judged) >= 8  # the check looks at the scripts it means to
    for path in judged:
        assert "with_load(" in path.read_text(encoding="utf-8"), path.name
