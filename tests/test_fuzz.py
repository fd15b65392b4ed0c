"""Bad input never crashes: seeded mutations of every input type through the CLI (tests/fuzz_cli.py), in a child
process under a 4 GB memory limit, so that a segfault, the memory limit or a hang fails this test too."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CASES = 40  # four of each of the ten input types
HANG_GUARD_S = 600  # not a speed check: a bound so that a run that never ends fails instead of blocking the suite


def test_mutated_inputs_give_a_one_line_error_naming_the_file_never_a_traceback(tmp_path: Path) -> None:
    work = tmp_path / "fuzz"
    proc = subprocess.run([sys.executable, "-m", "tests.fuzz_cli", "--work", str(work), "--seed", "7",
                           "--cases", str(CASES)], cwd=ROOT, capture_output=True, text=True, timeout=HANG_GUARD_S)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    last = lines[-1] if lines else {}
    assert proc.returncode == 0, f"the fuzzer died (signal or memory) at {last}: {proc.stderr[-800:]}"
    results = [d for d in lines if "exit" in d or "escaped" in d]
    assert len(results) == CASES
    escaped = [d for d in results if "escaped" in d]
    assert not escaped, "\n".join(f"{d['input']} ({d['mutation']}): {d['escaped']}\n{d['where']}" for d in escaped)
    by_input: dict[str, set[int]] = {}
    for d in results:
        assert d["exit"] in (0, 1, 2), d
        by_input.setdefault(d["input"], set()).add(d["exit"])
        if d["exit"] == 2:
            err = [x for x in d["stderr"].splitlines() if x.strip()]
            assert len(err) == 1 and err[0].startswith("blendwalk: error: "), d
            assert str(work) in err[0], d  # the message names the file at fault
    assert len(by_input) == 10
    assert all(2 in codes for name, codes in by_input.items() if name != "log"), by_input  # the mutations bite
