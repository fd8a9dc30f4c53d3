"""The package imports and the CLI answers without heavy dependencies."""

import subprocess
import sys

from typer.testing import CliRunner

from strep.cli import app


def test_version_through_cli_runner() -> None:
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.startswith("strep ")


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys; sys.argv=['strep','--help']\n"
        "from strep.cli import main\n"
        "try:\n    main()\nexcept SystemExit:\n    pass\n"
        "heavy=[m for m in ('pinocchio','open3d','cv2','matplotlib','mujoco','ray') "
        "if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout
