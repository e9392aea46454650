"""What one `run` imports: pandas (and pyarrow under it) only where a frame is read, never to write
a log's results (a second of a warm run's few, docs: the warm-run figures of the README)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_a_run_with_plots_imports_no_pandas(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from sideslip_cli.cli import main\n"
        "try:\n"
        "    main.main(['-q', 'run', sys.argv[1], '--engine', 'numpy', '--observers', 'kf', '--out', sys.argv[2]],"
        " standalone_mode=False)\n"
        "except SystemExit as exc:\n"
        "    assert not exc.code, exc.code\n"
        "print(' '.join(m for m in ('pandas', 'pyarrow', 'numba') if m in sys.modules))\n"
        "assert 'matplotlib' in sys.modules\n")
    log = REPO / "examples" / "blf-lane-change" / "lane_change_88kmh_mu020.blf"
    done = subprocess.run([sys.executable, "-c", code, str(log), str(tmp_path / "out")], cwd=REPO,
                          capture_output=True, text=True, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == []
    folder = tmp_path / "out" / log.stem
    assert sorted(p.name for p in folder.iterdir()) == ["plots.pdf", "rms.csv", "summary.json", "timeseries.csv"]
