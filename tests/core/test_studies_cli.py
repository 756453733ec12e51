"""flrs-study without the ``studies`` extra: one line naming the extra, exit status 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flrs_core.studies import cli


@pytest.mark.parametrize(
    "study, module", [("two-contact", "matplotlib"), ("peers", "qoco"), ("peers", "daqp")]
)
def test_missing_extra_is_one_line_and_status_2(study, module, monkeypatch, tmp_path, capsys):
    for name in list(sys.modules):
        if name == module or name.startswith(module + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # `import module` raises ModuleNotFoundError
    assert cli.main([study, "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert module in err and "pip install 'flrs_ros[studies]'" in err


def test_other_missing_modules_keep_their_traceback(monkeypatch, tmp_path):
    def broken(name, out, quick=False):
        raise ModuleNotFoundError("No module named 'numpy_typo'", name="numpy_typo")

    monkeypatch.setattr(cli, "run_study", broken)
    with pytest.raises(ModuleNotFoundError, match="numpy_typo"):
        cli.main(["planar", "--quick", "--out", str(tmp_path)])


def test_console_entry_point_exits_2_without_traceback(tmp_path):
    code = (
        "import runpy, sys; sys.modules['matplotlib'] = None; "
        f"sys.argv = ['flrs-study', 'two-contact', '--quick', '--out', {str(tmp_path)!r}]; "
        "runpy.run_module('flrs_core.studies', run_name='__main__')"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert out.stderr.strip().startswith("flrs-study: error:") and "flrs_ros[studies]" in out.stderr
