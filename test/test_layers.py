"""The layers of docs/architecture.md hold: core without rclpy, nodes without numba, no cycle."""
from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys
from typing import Dict, List, Set

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'qref_ros'


def _loaded_after(imports: str, module: str) -> bool:
    code = f'import sys\n{imports}\nprint({module!r} in sys.modules)'
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          check=True, cwd=ROOT)
    return done.stdout.strip() == 'True'


def _modules(folder: Path) -> List[str]:
    return sorted('.'.join(p.relative_to(ROOT).with_suffix('').parts).replace('.__init__', '')
                  for p in folder.rglob('*.py'))


def test_the_core_never_imports_rclpy():
    imports = '\n'.join(f'import {m}' for m in _modules(PACKAGE / 'core'))
    assert not _loaded_after(imports, 'rclpy')
    assert _loaded_after('import qref_ros.ros.nodes.common', 'rclpy')  # the check can fail


def test_the_ideal_nodes_do_not_load_numba():
    nodes = ('gyro_emulator', 'attitude_integrator', 'drift_evaluator', 'consumers')
    assert not _loaded_after('\n'.join(f'import qref_ros.ros.nodes.{n}' for n in nodes), 'numba')
    assert _loaded_after('import qref_ros.core.experiment', 'numba')  # the check can fail


def _top_level_imports(path: Path, name: str) -> Set[str]:
    """Return the qref_ros modules ``path`` imports when imported (not inside functions)."""
    found: Set[str] = set()
    package = name if path.name == '__init__.py' else name.rpartition('.')[0]
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parts = package.split('.')
                base = '.'.join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            found |= {base} | {f'{base}.{a.name}' for a in node.names}
    return {m for m in found if m.startswith('qref_ros')}


def test_no_import_cycle():
    names = _modules(PACKAGE)
    graph: Dict[str, Set[str]] = {}
    for name in names:
        path = ROOT / (name.replace('.', '/') + '.py')
        if not path.exists():
            path = ROOT / name.replace('.', '/') / '__init__.py'
        graph[name] = {m for m in _top_level_imports(path, name) if m in names and m != name}
    cycles = []
    state: Dict[str, int] = {}

    def visit(name: str, trail: List[str]) -> None:
        state[name] = 1
        for other in sorted(graph[name]):
            if state.get(other) == 1 and not name.startswith(other + '.'):
                cycles.append(trail + [name, other])
            elif other not in state:
                visit(other, trail + [name])
        state[name] = 2

    for name in names:
        if name not in state:
            visit(name, [])
    assert not cycles, cycles[:3]
