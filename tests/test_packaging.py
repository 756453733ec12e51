"""The package layout promises of the foundation: the core is ROS-free, the ament_python
metadata agrees with setup.py, and the console scripts are where `ros2 run` looks."""

import ast
import configparser
import os
import pathlib
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_flrs_core_imports_without_rclpy():
    # A fresh interpreter in which rclpy and every ROS message package cannot be found.
    code = r"""
import importlib.abc, sys
BLOCKED = ("rclpy", "flrs_interfaces", "geometry_msgs", "std_msgs", "rosidl_parser", "flrs_ros")
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError("blocked for this test: " + name)
        return None
sys.meta_path.insert(0, Block())
import flrs_core
r = flrs_core.solve(flrs_core.SEED_GRASPS[3], [1.0, 0, 0, 0, 0, 0])
assert r.converged, r
leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
assert not leaked, leaked
print("ok")
"""
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=240
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_no_module_of_flrs_core_mentions_rclpy_in_an_import():
    offenders = []
    for path in (ROOT / "flrs_core").rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                if n.split(".")[0] in ("rclpy", "flrs_interfaces", "flrs_ros"):
                    offenders.append(f"{path.relative_to(ROOT)}: {n}")
    assert not offenders


def _package_xml():
    return ET.parse(ROOT / "package.xml").getroot()


def test_package_xml_is_format_3_ament_python_named_flrs_ros():
    root = _package_xml()
    assert root.get("format") == "3"
    assert root.findtext("name") == "flrs_ros"
    assert root.find("export").findtext("build_type") == "ament_python"


def test_package_xml_declares_every_runtime_dependency():
    deps = {e.text for e in _package_xml().findall("exec_depend")}
    for needed in (
        "rclpy",
        "geometry_msgs",
        "std_msgs",
        "visualization_msgs",
        "diagnostic_msgs",
        "flrs_interfaces",
        "python3-numpy",
        "python3-scipy",
        "python3-numba",
        "python3-yaml",
    ):  # python3-yaml: flrs_ros.params reads config/*.yaml
        assert needed in deps, needed


def test_ros_extra_declares_pyyaml():
    # flrs_ros.params imports yaml; a venv install must not rely on rclpy pulling it in.
    from importlib.metadata import requires

    reqs = [r.replace(" ", "").lower() for r in requires("flrs_ros") or []]
    assert any(r.startswith("pyyaml") and 'extra=="ros"' in r for r in reqs), reqs


def test_python_requires_is_the_interface_packages():
    import tomllib

    tree = ast.parse((ROOT / "setup.py").read_text())
    declared = [
        kw.value.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        for kw in node.keywords
        if kw.arg == "python_requires"
    ]
    pyproject = tomllib.loads((ROOT / "flrs_interfaces_py" / "pyproject.toml").read_text())
    assert declared == [">=3.11"] == [pyproject["project"]["requires-python"]]


def test_interface_package_is_an_ament_cmake_package_named_flrs_interfaces():
    root = ET.parse(ROOT / "flrs_interfaces_py" / "package.xml").getroot()
    assert root.findtext("name") == "flrs_interfaces"
    assert root.find("export").findtext("build_type") == "ament_cmake"
    groups = {e.text for e in root.findall("member_of_group")}
    assert "rosidl_interface_packages" in groups


def test_versions_agree():
    tree = ast.parse((ROOT / "setup.py").read_text())
    versions = [
        kw.value.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        for kw in node.keywords
        if kw.arg == "version"
    ]
    assert versions == [_package_xml().findtext("version")]


def test_scripts_go_to_lib_flrs_ros_for_ros2_run():
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    assert cfg["develop"]["script_dir"] == "$base/lib/flrs_ros"
    assert cfg["install"]["install_scripts"] == "$base/lib/flrs_ros"
    assert (ROOT / "resource" / "flrs_ros").exists()


def test_console_scripts_are_installed_and_point_at_main():
    from importlib.metadata import entry_points

    eps = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert eps.get("solver_node") == "flrs_ros.entry:solver_node"
    assert eps.get("load_generator_node") == "flrs_ros.entry:load_generator_node"
    assert eps.get("flrs-compile") == "flrs_core.compile:main"
    bindir = pathlib.Path(sys.executable).parent
    assert (bindir / "solver_node").exists() or (
        bindir.parent / "lib" / "flrs_ros" / "solver_node"
    ).exists()


def test_readme_opens_with_the_two_commands_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = readme.split("```")
    first_code = [b for b in blocks[1::2]][:2]
    commands = [
        line.strip()
        for b in first_code
        for line in b.splitlines()
        if line.strip() and not line.strip().startswith("#") and line.strip() not in ("bash", "sh")
    ]
    assert commands[:2] == ["bash scripts/dev.sh demo", "bash scripts/dev.sh test"]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "bash scripts/dev.sh test" in ci


def test_colcon_builds_both_packages_and_puts_the_scripts_where_ros2_run_looks(tmp_path):
    """The README's colcon command, in a copy of the checkout, against the venv's ROS."""
    import os
    import shutil

    import pytest

    colcon = shutil.which("colcon") or str(pathlib.Path(sys.executable).parent / "colcon")
    if not os.path.exists(colcon):
        pytest.skip("colcon is not installed in this environment")
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    ws = tmp_path / "ws"
    for rel in files:
        if rel.startswith((".venv", "log/", "results/")):
            continue
        src = ROOT / rel
        if src.is_file():
            (ws / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, ws / rel)
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = sys.prefix
    env["PATH"] = str(pathlib.Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    out = subprocess.run(
        [colcon, "build", "--merge-install", "--base-paths", ".", "flrs_interfaces_py"],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    for script in ("solver_node", "load_generator_node"):
        path = ws / "install" / "lib" / "flrs_ros" / script
        assert path.exists(), script
        assert "flrs_ros.entry" in path.read_text() or "load_entry_point" in path.read_text()
    assert (ws / "install" / "share" / "flrs_ros" / "config" / "solver_node.yaml").exists()
    assert list((ws / "install").rglob("flrs_interfaces/msg/_contact_forces.py"))
    build_log = "".join(
        p.read_text(errors="replace") for p in (ws / "log").rglob("flrs_ros/stdout*.log")
    )
    assert "flrs-compile: kernels ready in" in build_log, build_log[-3000:]
    _installed_solver_starts_without_compiling(ws, env)


def _installed_solver_starts_without_compiling(ws, env):
    """The colcon-installed solver_node (a copy of the source at a new path) loads the
    kernels this checkout compiled instead of compiling them again."""
    import signal
    import time

    import flrs_core

    flrs_core.warmup()  # the shared cache holds this source's kernels from here on
    env = dict(env, ROS_AUTOMATIC_DISCOVERY_RANGE="OFF", PYTHONUNBUFFERED="1")
    where = subprocess.run(
        [
            "bash",
            "-c",
            f"source {ws}/install/setup.bash && exec {sys.executable} "
            "-c 'import flrs_core; print(flrs_core.__file__)'",
        ],
        env=env,
        cwd=ws.parent,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert where.stdout.strip().startswith(str(ws / "install")), where.stdout + where.stderr
    script = ws / "install" / "lib" / "flrs_ros" / "solver_node"
    proc = subprocess.Popen(
        ["bash", "-c", f"source {ws}/install/setup.bash && exec {script}"],
        env=env,
        cwd=ws.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    try:
        deadline = time.monotonic() + 180.0
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "ready:" in line:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    log = "".join(lines)
    assert proc.returncode == 0, log
    assert "ready:" in log and "(0 compiled," in log, log


@pytest.mark.parametrize(
    "inherited, expected",
    [(None, "LOCALHOST"), ("SUBNET", "LOCALHOST"), ("SYSTEM_DEFAULT", "LOCALHOST"), ("OFF", "OFF")],
)
def test_dev_sh_keeps_dds_on_loopback_whatever_the_caller_exported(inherited, expected):
    env = {k: v for k, v in os.environ.items() if k != "ROS_AUTOMATIC_DISCOVERY_RANGE"}
    if inherited is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = inherited
    out = subprocess.run(
        [
            "bash",
            str(ROOT / "scripts" / "dev.sh"),
            "run",
            "python",
            "-c",
            "import os; print(os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])",
        ],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == expected
