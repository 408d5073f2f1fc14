"""The layers of docs/architecture.md hold, imports inside functions included."""
from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys
from typing import Dict, List, Set, Tuple

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / 'qref_ros'

LEAVES = ('checks', 'config', 'signals')
"""Loose modules every layer may import; they import only each other."""
MAY_IMPORT: Dict[str, Tuple[str, ...]] = {
    'core': (),
    'imu': ('core',),
    'stream': ('core', 'imu'),
    'bag': ('core', 'imu', 'stream'),
    'studies': ('core', 'imu'),
    'ros': ('core', 'imu', 'stream', 'bag'),
    'runs': ('core', 'imu', 'stream', 'bag', 'studies', 'ros'),
    'cli': ('core', 'imu', 'stream', 'bag', 'studies', 'ros', 'runs'),
    'testing': ('core', 'imu', 'stream', 'bag', 'ros', 'runs', 'cli'),
    '__main__': ('cli',),
}
"""Layer → the layers below it that it may import (besides itself and the leaves)."""
ROS_LAYERS = ('ros', 'runs', 'testing')
"""The only layers that may import rclpy or ROS message packages."""
COMPILED = ('qref_ros.core._kernels', 'qref_ros.imu._kernels')
"""The only files that may import numba."""
MAX_LOOSE_MODULES = 4


def _sources() -> Dict[str, str]:
    """Return the source text of every module of the package, by module name."""
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        name = '.'.join(path.relative_to(ROOT).with_suffix('').parts)
        out[name[:-len('.__init__')] if name.endswith('.__init__') else name] = path.read_text()
    return out


def _imports(text: str) -> Set[str]:
    """Every module a source imports: at its top level, in functions, under TYPE_CHECKING."""
    found: Set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            found.add('.' * node.level + (node.module or ''))
            found |= {f'{node.module}.{a.name}' for a in node.names}
    return found


def _layer(module: str) -> str:
    parts = module.split('.')
    return parts[1] if len(parts) > 1 else 'qref_ros'


def layer_violations(sources: Dict[str, str]) -> List[str]:
    """Return the imports that go up or sideways, relative ones, ROS or numba out of place."""
    wrong = []
    for name, text in sources.items():
        layer = _layer(name)
        for other in _imports(text):
            top = other.split('.')[0]
            if other.startswith('.'):
                wrong.append(f'{name}: relative import {other}')
            elif (top in ('rclpy', 'rcl_interfaces', 'builtin_interfaces')
                  or top.endswith('_msgs')) and layer not in ROS_LAYERS:
                wrong.append(f'{name}: {other} (ROS outside {", ".join(ROS_LAYERS)})')
            elif top == 'numba' and name not in COMPILED:
                wrong.append(f'{name}: numba outside {", ".join(COMPILED)}')
            elif other in sources:
                target = _layer(other)
                if layer in LEAVES:
                    allowed = target in LEAVES or other == 'qref_ros'
                else:
                    allowed = (target in (layer, 'qref_ros') or target in LEAVES
                               or target in MAY_IMPORT.get(layer, ()))
                if not allowed:
                    wrong.append(f'{name} -> {other}')
    return wrong


def import_cycles(sources: Dict[str, str]) -> List[List[str]]:
    """Return the circles of imports between modules, imports inside functions included."""
    graph = {name: {m for m in _imports(text) if m in sources and m != name
                    and not name.startswith(m + '.')} for name, text in sources.items()}
    cycles: List[List[str]] = []
    state: Dict[str, int] = {}

    def visit(name: str, trail: List[str]) -> None:
        state[name] = 1
        for other in sorted(graph[name]):
            if state.get(other) == 1:
                cycles.append(trail + [name, other])
            elif other not in state:
                visit(other, trail + [name])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [])
    return cycles


def test_each_layer_imports_only_the_layers_below_it():
    assert not layer_violations(_sources())


def test_no_import_cycle_even_through_functions():
    assert not import_cycles(_sources())


def test_the_checks_see_imports_inside_functions():
    planted = {
        'qref_ros.core.a': 'def f():\n    from qref_ros.ros import b\n    import numba\n',
        'qref_ros.ros.b': 'import rclpy\nfrom qref_ros.core import a\n',
        'qref_ros.core.c': 'from .a import f\nif 0:\n    from std_msgs.msg import String\n',
    }
    wrong = layer_violations(planted)
    assert 'qref_ros.core.a -> qref_ros.ros.b' in wrong
    assert any('numba outside' in line for line in wrong)
    assert any('relative import' in line for line in wrong)
    assert any('std_msgs.msg' in line for line in wrong)
    assert not any(line.startswith('qref_ros.ros.b') for line in wrong)
    assert import_cycles(planted)


def test_at_most_four_loose_modules():
    loose = sorted(p.name for p in PACKAGE.glob('*.py')
                   if p.name not in ('__init__.py', '__main__.py'))
    assert len(loose) <= MAX_LOOSE_MODULES, loose
    assert set(LEAVES) | {'testing'} >= {name[:-3] for name in loose}


def _loaded_after(imports: str, module: str) -> bool:
    code = f'import sys\n{imports}\nprint({module!r} in sys.modules)'
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          check=True, cwd=ROOT)
    return done.stdout.strip() == 'True'


def test_the_core_never_loads_rclpy():
    imports = '\n'.join(f'import {name}' for name in _sources()
                        if _layer(name) in ('core', 'imu', 'stream', 'bag', 'studies'))
    assert not _loaded_after(imports, 'rclpy')
    assert _loaded_after('import qref_ros.ros.nodes.common', 'rclpy')  # the check can fail


def test_the_ideal_nodes_do_not_load_numba():
    nodes = ('gyro_emulator', 'attitude_integrator', 'drift_evaluator', 'consumers')
    assert not _loaded_after('\n'.join(f'import qref_ros.ros.nodes.{n}' for n in nodes),
                             'numba')
    assert _loaded_after('import qref_ros.core.experiment', 'numba')  # the check can fail
