"""The type check: mypy, configured in pyproject.toml ([tool.mypy]), passes on the packages it
covers, and is strict enough to catch an attribute a class does not define (the mixin pattern
the SUMO plant once had)."""

import subprocess
import sys
from pathlib import Path

import mypy  # noqa: F401 (in the test extra: a missing type checker fails, never skips)

ROOT = Path(__file__).resolve().parents[1]


def _mypy(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )


def test_the_covered_packages_type_check():
    done = _mypy()
    assert done.returncode == 0, done.stdout + done.stderr


def test_an_attribute_the_class_does_not_define_is_an_error(tmp_path):
    module = tmp_path / "mixin.py"
    module.write_text(
        "class Placement:\n"
        "    def depart(self) -> float:\n"
        "        return self.depart_s  # defined by whoever mixes it in\n"
        "\n"
        "\n"
        "def untyped(x):\n"
        "    return x\n"
    )
    done = _mypy(str(module))
    assert done.returncode == 1
    assert '"Placement" has no attribute "depart_s"' in done.stdout  # [attr-defined]
    assert "Function is missing a type annotation  [no-untyped-def]" in done.stdout
