"""The workspace is a real ROS 2 workspace: every package.xml parses (format 3), names the
right build type, and declares as a dependency every package its Python code imports; the
setup.py files ship the files ROS tooling needs; the venv has them installed."""
import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import catkin_pkg.package as catkin_pkg_package  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
PY_PACKAGES = ["field_world", "bee_agent", "swarm_sim", "hive_supervisor", "pollinate"]
ALL_PACKAGES = ["bee_interfaces"] + PY_PACKAGES

# Python import name -> rosdep key / ROS package name
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "numba": "python3-numba",
    "llvmlite": "python3-numba",
    "rclpy": "rclpy",
    "rcl_interfaces": "rcl_interfaces",
    "nav_msgs": "nav_msgs",
    "diagnostic_msgs": "diagnostic_msgs",
    "std_msgs": "std_msgs",
    "geometry_msgs": "geometry_msgs",
    "builtin_interfaces": "builtin_interfaces",
    "bee_interfaces": "bee_interfaces",
    "field_world": "field_world",
    "bee_agent": "bee_agent",
    "swarm_sim": "swarm_sim",
    "hive_supervisor": "hive_supervisor",
    "pollinate": "pollinate",
}
# package.xml entries that no import stands for: what an ament_python package needs at run
# time besides its imports (none today) -- kept explicit so that "exactly" stays checkable.
DECLARED_WITHOUT_IMPORT = {pkg: set() for pkg in PY_PACKAGES}

# The package graph (brief): field_world <- bee_agent <- {swarm_sim, hive_supervisor} <- pollinate.
# A package may import those on its left only; bee_interfaces (messages) is for the nodes.
ALLOWED_EDGES = {
    "field_world": {"bee_interfaces"},
    "bee_agent": {"field_world"},
    "swarm_sim": {"field_world", "bee_agent", "bee_interfaces"},
    "hive_supervisor": {"field_world", "bee_agent", "bee_interfaces"},
    "pollinate": {"field_world", "bee_agent", "swarm_sim", "hive_supervisor", "bee_interfaces"},
}
# Within a package, only these modules touch ROS; nothing else imports them ("nodes depend on
# the logic, never the reverse").
ROS_MODULES = {"node", "ros_convert", "ros_runtime", "topics"}
ROS_IMPORTS = {"rclpy", "bee_interfaces", "rcl_interfaces", "nav_msgs", "builtin_interfaces", "std_msgs",
               "geometry_msgs"}
OPTIONAL_EXCEPTIONS = {"ImportError", "ModuleNotFoundError", "Exception", "BaseException"}


def parse(pkg):
    return catkin_pkg_package.parse_package(str(REPO / pkg / "package.xml"))


def _handles_import_error(handler):
    if handler.type is None:  # bare except
        return True
    types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(t, ast.Name) and t.id in OPTIONAL_EXCEPTIONS for t in types)


class _ImportCollector(ast.NodeVisitor):
    """Modules imported anywhere in one file, split into required and optional (inside
    ``try: ... except ImportError:``). Names are absolute dotted module names; relative
    imports are resolved against ``module`` (the file's own dotted name)."""

    def __init__(self, module="", is_package=False):
        self.required, self.optional = set(), set()
        self.eager = set()  # required and at module level (not inside a function)
        self._optional_depth = 0
        self._function_depth = 0
        parts = module.split(".") if module else []
        self._package = parts if is_package else parts[:-1]

    def visit_Try(self, node):
        optional = any(_handles_import_error(h) for h in node.handlers)
        self._optional_depth += optional
        for stmt in node.body:
            self.visit(stmt)
        self._optional_depth -= optional
        for part in node.handlers + node.orelse + node.finalbody:
            self.visit(part)

    visit_TryStar = visit_Try

    def visit_FunctionDef(self, node):
        self._function_depth += 1
        self.generic_visit(node)
        self._function_depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef

    def _add(self, name):
        (self.optional if self._optional_depth else self.required).add(name)
        if not self._optional_depth and not self._function_depth:
            self.eager.add(name)

    def visit_Import(self, node):
        for alias in node.names:
            self._add(alias.name)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self._package[:len(self._package) - (node.level - 1)]
            base = ".".join(base + ([node.module] if node.module else []))
        else:
            base = node.module
        if not base:
            return
        self._add(base)
        for alias in node.names:  # `from pkg import submodule`
            self._add(base + "." + alias.name)


def _collectors(pkg):
    """{dotted module name: its _ImportCollector} for every module of ``pkg``."""
    root = REPO / pkg
    files = {}
    for path in sorted((root / pkg).rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        is_pkg = rel.name == "__init__"
        module = ".".join(rel.parts[:-1] if is_pkg else rel.parts)
        c = _ImportCollector(module, is_pkg)
        c.visit(ast.parse(path.read_text(), filename=str(path)))
        files[module] = c
    return files


def top(name):
    return name.split(".")[0]


def imports_of(pkg):
    """(required, optional) top-level module names imported by the package's Python code.

    An import inside ``try/except ImportError`` is optional, and so is every import of a
    module of the package that the package probes that way and never imports eagerly at
    module level (e.g. a numba kernel module probed by ``try: from . import _kernels``
    and imported lazily inside the functions that use it)."""
    files = _collectors(pkg)
    eager = set().union(*(c.eager for c in files.values())) if files else set()
    probed = set().union(*(c.optional for c in files.values())) if files else set()
    optional_modules = {m for m in files if m in probed and m not in eager and m != pkg}
    required, optional = set(), set()
    for module, c in files.items():
        if module in optional_modules:
            optional |= {top(n) for n in c.required | c.optional}
        else:
            required |= {top(n) for n in c.required}
            optional |= {top(n) for n in c.optional}
    return required, optional - required


def run_deps(pkg):
    p = parse(pkg)
    return {d.name for d in p.exec_depends + p.run_depends + p.build_export_depends}


@pytest.mark.parametrize("pkg", ALL_PACKAGES)
def test_package_xml_parses(pkg):
    p = parse(pkg)
    p.validate()
    assert p.name == pkg
    assert p.package_format == 3
    expected = "ament_cmake" if pkg == "bee_interfaces" else "ament_python"
    assert p.get_build_type() == expected
    assert p.maintainers and p.licenses and p.description.strip()


def test_bee_interfaces_is_an_interface_package():
    p = parse("bee_interfaces")
    assert "rosidl_interface_packages" in [g.name for g in p.member_of_groups]
    assert "rosidl_default_generators" in [d.name for d in p.buildtool_depends]
    assert "rosidl_default_runtime" in [d.name for d in p.exec_depends]
    assert "rosidl_generate_interfaces(" in (REPO / "bee_interfaces" / "CMakeLists.txt").read_text()


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_package_xml_lists_exactly_the_imports(pkg):
    """Every import (required or optional) is declared, and every declared run dependency is
    imported somewhere in the package."""
    required, optional = imports_of(pkg)
    unknown = {m for m in required | optional
               if m not in ROSDEP_KEYS and m not in sys.stdlib_module_names and m != pkg}
    assert not unknown, f"{pkg} imports {sorted(unknown)}: add them to ROSDEP_KEYS and package.xml"
    needed = {ROSDEP_KEYS[m] for m in required if m in ROSDEP_KEYS and m != pkg}
    may = {ROSDEP_KEYS[m] for m in optional if m in ROSDEP_KEYS}
    declared = run_deps(pkg)
    missing = needed - declared
    assert not missing, f"{pkg}/package.xml lacks exec dependencies {sorted(missing)}"
    unused = declared - needed - may - DECLARED_WITHOUT_IMPORT[pkg]
    assert not unused, f"{pkg}/package.xml declares {sorted(unused)}, which its code never imports"


def _module_imports(pkg):
    """{module name: set of imported dotted names} for every module of ``pkg``."""
    return {module: c.required | c.optional for module, c in _collectors(pkg).items()}


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_package_graph(pkg):
    """No module imports a package against the graph field_world <- bee_agent <- {swarm_sim,
    hive_supervisor} <- pollinate (swarm_sim and hive_supervisor never import each other)."""
    ours = set(ALLOWED_EDGES)
    bad = []
    for module, names in _module_imports(pkg).items():
        for name in names:
            t = top(name)
            if (t in ours or t == "bee_interfaces") and t != pkg and t not in ALLOWED_EDGES[pkg]:
                bad.append(f"{module} imports {name}")
    assert not bad, "imports against the package graph:\n" + "\n".join(bad)


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_only_node_modules_touch_ros(pkg):
    """The logic never imports ROS or a node module; only the ROS modules do."""
    bad = []
    for module, names in _module_imports(pkg).items():
        leaf = module.split(".")[-1]
        if leaf in ROS_MODULES:
            continue
        for name in names:
            if top(name) in ROS_IMPORTS or name.split(".")[-1] in ("node", "ros_convert", "ros_runtime"):
                bad.append(f"{module} imports {name}")
    assert not bad, "ROS imports outside the node modules:\n" + "\n".join(bad)


def test_graph_check_catches_a_forbidden_edge():
    """The graph test's scan sees an edge hidden in a function (as an offline tool would be)."""
    tree = ast.parse("def f():\n    from swarm_sim.micro import MicroModel\n")
    c = _ImportCollector("hive_supervisor.x")
    c.visit(tree)
    assert "swarm_sim.micro" in c.required and "swarm_sim" not in ALLOWED_EDGES["hive_supervisor"]


def test_import_scan_treats_guarded_imports_as_optional():
    tree = ast.parse(
        "import numpy as np\n"
        "from scipy import optimize\n"
        "from . import _kernels\n"
        "try:\n    import numba\nexcept ImportError:\n    numba = None\n"
        "def f():\n    import yaml\n")
    c = _ImportCollector("pkg.mod")
    c.visit(tree)
    assert {top(n) for n in c.required} == {"numpy", "scipy", "yaml", "pkg"}
    assert "pkg._kernels" in c.required
    assert c.optional == {"numba"}
    assert "yaml" not in c.eager and "numpy" in c.eager


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_setup_files(pkg):
    setup_py = (REPO / pkg / "setup.py").read_text()
    assert (REPO / pkg / "resource" / pkg).is_file()
    assert (REPO / pkg / pkg / "__init__.py").is_file()
    assert "share/ament_index/resource_index/packages" in setup_py
    assert "package.xml" in setup_py
    cfg = (REPO / pkg / "setup.cfg").read_text()
    assert f"$base/lib/{pkg}" in cfg  # where `ros2 run` looks for executables


EXECUTABLES = {
    "field_world": ["field_world_node"],
    "bee_agent": [],
    "swarm_sim": ["swarm_sim_node"],
    "hive_supervisor": ["hive_supervisor_node"],
    "pollinate": ["pollinate"],
}


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_installed_in_venv(pkg):
    """scripts/setup_env.sh installed the package editable, with its entry points, ament
    index marker and package.xml in the venv prefix."""
    prefix = Path(sys.prefix)
    assert (prefix / "share" / "ament_index").is_dir(), \
        f"{prefix}/share/ament_index missing: run the tests with the project venv (make test)"
    from importlib.metadata import entry_points

    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    for exe in EXECUTABLES[pkg]:
        assert (prefix / "bin" / exe).is_file(), exe
        assert scripts[exe].split(":")[0].startswith(pkg + ".")
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory(pkg))
    assert (share / "package.xml").is_file()
    if (REPO / pkg / "config").is_dir():
        for f in (REPO / pkg / "config").glob("*.yaml"):
            assert (share / "config" / f.name).is_file()


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_yaml_data_ship_with_package(pkg, tmp_path):
    """Every scenarios/*.yaml and data/**/*.yaml inside the Python package is picked up by
    setup.py's package_data, so it ships in a non-editable (colcon / wheel) install too."""
    src = REPO / pkg / pkg
    wanted = {f.relative_to(src) for f in
              list(src.glob("scenarios/*.yaml")) + list(src.glob("data/**/*.yaml"))}
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(tmp_path)],
                   cwd=REPO / pkg, env=env, check=True, capture_output=True, timeout=120)
    built = {f.relative_to(tmp_path / pkg) for f in (tmp_path / pkg).rglob("*.yaml")}
    assert wanted <= built, f"not shipped: {sorted(map(str, wanted - built))}"


def test_ament_index_finds_bee_interfaces():
    assert (Path(sys.prefix) / "share" / "bee_interfaces").is_dir(), \
        "bee_interfaces not installed in this interpreter's prefix: run the tests with the project venv"
    from ament_index_python.packages import get_package_share_directory

    assert os.path.samefile(get_package_share_directory("bee_interfaces"),
                            Path(sys.prefix) / "share" / "bee_interfaces")


def test_packages_import_as_regular_packages_from_repo_root():
    """From the repo root, `import field_world` must find <repo>/field_world/field_world, not
    the outer folder <repo>/field_world as a namespace package (setup_env.sh installs the
    packages with editable_mode=compat for this)."""
    code = ("import importlib.util, json; print(json.dumps({p: importlib.util.find_spec(p).origin "
            f"for p in {PY_PACKAGES!r}}}))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    import json

    origins = json.loads(out.strip().splitlines()[-1])
    for pkg in PY_PACKAGES:
        assert origins[pkg] == str(REPO / pkg / pkg / "__init__.py"), (pkg, origins[pkg])
