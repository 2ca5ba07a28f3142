"""The processes that need no network load no torch: importing it costs a process 1-3 s of CPU
here, and a host starts many of them (an actor supervisor beside its workers, `doomfleet keys`
in a deployment's set-up, `doomfleet --help`). Each case runs in a fresh interpreter and lists
the heavy modules it loaded."""
import subprocess
import sys

import pytest

HEAVY = ("torch", "vizdoom", "matplotlib")

CASES = {
    "the actor supervisor": "import actor.supervisor",
    "`doomfleet --help`": "from doomfleet.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass",
    "`doomfleet actor --help`": "from doomfleet.cli import main\ntry:\n    main(['actor', '--help'])\nexcept SystemExit:\n    pass",
    "`doomfleet keys`": "import sys\nfrom doomfleet.cli import main\nassert main(['keys', sys.argv[1]]) == 0",
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_loads_no_torch(case, tmp_path):
    code = CASES[case] + f"\nimport sys\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "keys")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "[]", (case, r.stdout[-500:])

