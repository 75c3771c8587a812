"""`colcon build` of the repository, as on a ROS 2 machine: the install tree that
`ros2 run` / `ros2 launch` use, and an installed node run from it.

colcon (PyPI `colcon-common-extensions`, a test extra) is taken from this
interpreter's venv. It builds into a temporary directory: --base-paths is the
repository, build, install and log bases are in tmp, cwd is tmp, so nothing is
written into the work tree. Both install modes are built: plain (copies) and
--symlink-install (what developers use).
"""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from sling_ros.core.vocabulary import LOOP_MODES
from sling_ros.nodes import LAUNCHED, NODES, RECORDER, SIM

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = "sling_ros"
COLCON = Path(sys.executable).parent / "colcon"
BUILD_TIMEOUT = 300  # s, bound on one `colcon build`
NODE_TIMEOUT = 20  # s, bound on a node rejecting its parameters
SHARED = ("config", "launch", "msg_docs")  # source folders installed to share/sling_ros
ROS_ENV = {"ROS_DOMAIN_ID": "87", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

pytestmark = pytest.mark.skipif(
    not COLCON.exists(),
    reason=f"colcon not installed beside {sys.executable} "
           "(pip install colcon-common-extensions, part of the test extras)")


class Built(types.SimpleNamespace):
    """tmp: the build's directory; prefix: install/sling_ros; env: after `. install/setup.sh`."""


@pytest.fixture(scope="module", params=["copy", "symlink"])
def built(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(f"colcon-{request.param}")
    repo_outputs = {d: (ROOT / d).exists() for d in ("build", "install", "log")}
    cmd = [str(COLCON), "--log-base", str(tmp / "log"), "build",
           "--base-paths", str(ROOT), "--build-base", str(tmp / "build"),
           "--install-base", str(tmp / "install")]
    if request.param == "symlink":
        cmd.append("--symlink-install")
    env = dict(os.environ, COLCON_HOME=str(tmp / "colcon_home"),  # no user defaults.yaml
               COLCON_LOG_PATH=str(tmp / "log"))
    env.pop("AMENT_PREFIX_PATH", None)
    out = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True,
                         timeout=BUILD_TIMEOUT)
    assert out.returncode == 0, f"colcon build failed:\n{out.stdout}\n{out.stderr}"
    assert f"Finished <<< {PACKAGE}" in out.stdout, out.stdout
    for d, existed in repo_outputs.items():
        assert existed or not (ROOT / d).exists(), f"colcon wrote {ROOT / d} into the repository"

    # The environment a user gets from `. install/setup.sh`, plus the venv's prefix
    # (rclpy's packages) on AMENT_PREFIX_PATH.
    setup = tmp / "install" / "setup.sh"
    dump = subprocess.run(["bash", "-c", f'. "{setup}" && env -0'], cwd=tmp, env=env,
                          capture_output=True, timeout=60)
    assert dump.returncode == 0, dump.stderr.decode()
    sourced = dict(kv.split("=", 1) for kv in dump.stdout.decode().split("\0") if "=" in kv)
    prefix = tmp / "install" / PACKAGE
    run_env = dict(sourced, **ROS_ENV, PYTHONUNBUFFERED="1",
                   AMENT_PREFIX_PATH=os.pathsep.join([str(prefix), sys.prefix]))
    return Built(mode=request.param, tmp=tmp, prefix=prefix, env=run_env)


def test_executables_where_ros2_run_looks(built):
    for spec in NODES:
        exe = built.prefix / "lib" / PACKAGE / spec.executable
        assert exe.is_file(), f"{exe} not installed"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"


def test_executables_run_this_venvs_python(built):
    for spec in NODES:
        first = (built.prefix / "lib" / PACKAGE / spec.executable).read_text().splitlines()[0]
        assert first.startswith("#!"), first
        interpreter = Path(first[2:].split()[0])
        assert interpreter.parent == Path(sys.executable).parent, (
            f"{spec.executable}: shebang {first!r} is not this venv's python ({sys.executable})")
        assert interpreter.exists()


def test_ament_index_and_package_xml(built):
    share = built.prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").is_file()
    assert (share / PACKAGE / "launch" / "sling.launch.py").is_file()


def test_every_shared_source_file_installed(built):
    """Every file of config/, launch/, msg_docs/ -- subfolders too (config/ros/) -- is in
    share/sling_ros under the same relative path."""
    missing = [str(p.relative_to(ROOT)) for folder in SHARED
               for p in sorted((ROOT / folder).rglob("*"))
               if p.is_file() and "__pycache__" not in p.parts
               and not (built.prefix / "share" / PACKAGE / p.relative_to(ROOT)).is_file()]
    assert not missing, f"not installed to share/{PACKAGE}: {missing}"


def test_installed_package_is_imported_from_the_install_tree(built):
    out = subprocess.run([sys.executable, "-c", "import sling_sim_node; print(sling_sim_node.__file__)"],
                         env=built.env, cwd=built.tmp, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    where = Path(out.stdout.strip())
    # copy: install/.../site-packages; symlink: build/sling_ros (symlinks into the repository)
    base = built.prefix if built.mode == "copy" else built.tmp / "build" / PACKAGE
    assert base in where.parents, f"sling_sim_node imported from {where}, not from {base}"


def test_installed_sim_node_rejects_a_bad_parameter(built):
    exe = built.prefix / "lib" / PACKAGE / NODES[0].executable
    assert NODES[0].executable == "sling_sim_node"  # the node whose mission check is exercised
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", "payload_mass:=-1.0"], env=built.env,
                            cwd=built.tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        stdout, stderr = proc.communicate(timeout=NODE_TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()  # by its PID
        stdout, stderr = proc.communicate()
        pytest.fail(f"{exe.name} still running after {NODE_TIMEOUT} s with payload_mass=-1.0:\n"
                    f"{stdout}\n{stderr}")
    assert proc.returncode == 2, f"exit {proc.returncode}\n{stdout}\n{stderr}"
    assert "payload_mass" in stderr, stderr


# -- the launch file, installed: no `launch` / `launch_ros` wheels here, so stand-ins
#    record what it builds.

class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    @property
    def name(self):
        return self.args[0]


def _stub_launch(monkeypatch):
    mods = {name: types.ModuleType(name) for name in
            ("launch", "launch.actions", "launch.conditions", "launch.substitutions", "launch_ros",
             "launch_ros.actions")}
    mods["launch"].LaunchDescription = type("LaunchDescription", (_Recorded,), {})
    mods["launch.actions"].DeclareLaunchArgument = type("DeclareLaunchArgument", (_Recorded,), {})
    mods["launch.conditions"].IfCondition = type("IfCondition", (_Recorded,), {})
    mods["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    mods["launch.substitutions"].PythonExpression = type("PythonExpression", (_Recorded,), {})
    mods["launch_ros.actions"].Node = type("Node", (_Recorded,), {})
    for name, mod in mods.items():
        monkeypatch.setitem(sys.modules, name, mod)
    return mods


def test_installed_launch_file_starts_every_node(built, monkeypatch):
    mods = _stub_launch(monkeypatch)
    monkeypatch.setenv("AMENT_PREFIX_PATH", built.env["AMENT_PREFIX_PATH"])
    path = built.prefix / "share" / PACKAGE / "launch" / "sling.launch.py"
    spec = importlib.util.spec_from_file_location("sling_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    actions = description.args[0]

    args = {a.args[0]: a.kwargs for a in actions
            if isinstance(a, mods["launch.actions"].DeclareLaunchArgument)}
    assert set(args) == {"mission", "mode"}
    default_mission = Path(args["mission"]["default_value"])
    assert default_mission == (built.prefix / "share" / PACKAGE / "config" / "ros"
                               / "paper_fig4.params.yaml")
    if (ROOT / "config" / "ros" / "paper_fig4.params.yaml").exists():
        assert default_mission.is_file()
    assert args["mode"]["default_value"] == "lockstep"
    assert set(args["mode"]["choices"]) == set(LOOP_MODES)

    nodes = [a.kwargs for a in actions if isinstance(a, mods["launch_ros.actions"].Node)]
    assert [(n["executable"], n["name"]) for n in nodes] == [(s.executable, s.name) for s in LAUNCHED]
    for node, spec_ in zip(nodes, LAUNCHED):
        assert node["package"] == PACKAGE and node["output"] == "screen"
        mission, *rest = node["parameters"]
        assert isinstance(mission, _LaunchConfiguration) and mission.name == "mission"
        has_mode = any(p.name == "mode" for p in spec_.params)
        want = [{"mode"}] * has_mode + [{"use_sim_time"}] * (spec_ is RECORDER)
        assert [set(d) for d in rest] == want
        for overrides in rest:  # each follows the mode argument
            ((key, value),) = overrides.items()
            if key == "mode":
                assert value.name == "mode"
            else:  # use_sim_time: in the modes the simulator runs in
                assert evaluate(value) == {m: m in SIM.modes for m in LOOP_MODES}
    assert sum(1 for n in nodes if any("mode" in d for d in n["parameters"][1:])) == sum(
        1 for spec_ in LAUNCHED if spec_.param("mode")) >= 3  # the plant, controller, supervisor
    # mode:=drivers leaves out the simulator and nothing else
    conditional = {n["executable"]: n["condition"] for n in nodes if n["condition"] is not None}
    assert list(conditional) == [SIM.executable]
    (expression,) = conditional[SIM.executable].args
    assert evaluate(expression) == {m: m in SIM.modes for m in LOOP_MODES}


def evaluate(expression) -> dict[str, bool]:
    """A recorded PythonExpression of the mode argument, evaluated for every mode."""
    (parts,) = expression.args
    return {mode: eval("".join(mode if isinstance(p, _LaunchConfiguration) else p  # noqa: S307
                               for p in parts)) for mode in LOOP_MODES}
