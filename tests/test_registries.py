"""Each name list written once, and each layout Python shares with C
checked field by field: the compiled loop's ``loop_t``, op kinds and end
reasons (``cosim/master/native/loop.c``) are what ctypes and the op
program (``program.py``) give them, as gcc compiles them."""
from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import fmus
from cosim.master import execution
from cosim.master.native import build, program
from cosim.scenario import resolver
from cosim.system import settings

def test_every_algorithm_a_scenario_may_name_has_its_class():
    assert tuple(execution.ALGORITHMS) == settings.ALGORITHMS
    assert all(cls.name == name for name, cls in execution.ALGORITHMS.items())


def test_the_project_fmus_are_one_list_with_a_slave_module_each():
    from fmus.fmi3 import fmi3_name

    assert resolver.PROJECT_FMUS == tuple(fmus.FMUS) + tuple(fmi3_name(n) for n in fmus.FMUS)
    on_disk = {f.stem for f in Path(fmus.__file__).parent.glob("auv2sm_*.py")}
    assert set(fmus.FMUS.values()) == on_disk


def _enum(name: str) -> list[str]:
    """The members of ``enum name`` in loop.c, in order."""
    body = re.search(r"enum %s \{(.*?)\};" % name, build.SOURCE.read_text(), re.S).group(1)
    return re.findall(r"\b([A-Z][A-Z0-9_]*)\b", body)


@pytest.fixture(scope="module")
def compiled(tmp_path_factory) -> dict[str, int]:
    """What gcc makes of loop.c: ``loop_t``'s size, each field's offset and
    size, OP_WIDTH and each enum member's value."""
    if shutil.which("gcc") is None or sys.platform == "win32":
        pytest.skip("needs gcc")
    tmp = tmp_path_factory.mktemp("loop-layout")
    lines = [f'#include "{build.SOURCE}"', "#include <stdio.h>", "int main(void) {",
             '    printf("sizeof %zu\\n", sizeof(loop_t));',
             '    printf("OP_WIDTH %d\\n", OP_WIDTH);']
    for name, _ in program._Loop._fields_:
        lines.append(f'    printf("offset.{name} %zu\\n", offsetof(loop_t, {name}));')
        lines.append(f'    printf("size.{name} %zu\\n", sizeof(((loop_t *)0)->{name}));')
    for member in _enum("op_kind") + _enum("end_reason"):
        lines.append(f'    printf("{member} %d\\n", (int){member});')
    lines += ["    return 0;", "}"]
    (tmp / "layout.c").write_text("\n".join(lines) + "\n")
    exe = tmp / "layout"
    subprocess.run(["gcc", "-Wall", "-Werror", "-std=c99", "-o", str(exe), str(tmp / "layout.c")],
                   check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return {k: int(v) for k, v in (line.split() for line in out.splitlines())}


def test_loop_t_fields_have_the_same_offsets_and_sizes_in_c_and_ctypes(compiled):
    assert compiled["sizeof"] == ctypes.sizeof(program._Loop)
    for name, ctype in program._Loop._fields_:
        assert compiled[f"offset.{name}"] == getattr(program._Loop, name).offset, name
        assert compiled[f"size.{name}"] == ctypes.sizeof(ctype), name


def test_op_kinds_and_end_reasons_have_the_c_values(compiled):
    assert compiled["OP_WIDTH"] == program.OP_WIDTH
    kinds = _enum("op_kind")
    ends = _enum("end_reason")
    assert kinds[0] == "OP_COPY" and ends[0] == "END_DONE"  # the enums were found
    for member in kinds:
        assert getattr(program, member.removeprefix("OP_")) == compiled[member], member
    for member in ends:
        assert getattr(program, member.removeprefix("END_")) == compiled[member], member
    # every kind the program emits for an FMI call is one loop.c knows
    emitted = {k for kinds_ in program.FMI_KINDS.values() for k in kinds_}
    assert emitted <= {compiled[m] for m in kinds}


def test_the_model_exchange_steppers_enums_are_me_c_s():
    """What a failed step names (``enum me_failure``, ``enum me_function``
    of me.c) is read by position in cosim/master/native/me.py."""
    from cosim.master.native import me

    source = build.SOURCE.with_name("me.c").read_text()

    def members(name: str) -> list[str]:
        body = re.search(r"enum %s \{(.*?)\};" % name, source, re.S).group(1)
        return re.findall(r"\b([A-Z][A-Z0-9_]*)\b", body)

    assert members("me_failure") == ["ME_" + n for n in (
        "NONE", "CALL", "TERMINATE", "NON_FINITE", "CHATTER", "NO_CONVERGENCE")]
    assert [getattr(me, m.removeprefix("ME_")) for m in members("me_failure")] == list(range(6))
    suffixes = [m.removeprefix("F_") for m in members("me_function")]
    assert len(suffixes) == len(me.FUNCTIONS) == 8
    for suffix, name in zip(suffixes, me.FUNCTIONS):  # a component's name or the FMI suffix
        assert suffix == name or suffix.replace("_", "").lower() == name.lower(), (suffix, name)


def test_the_bundled_packages_are_one_list():
    """An FMU bundles and hashes the packages the kernels' cache is keyed on."""
    from fmus import _runtime
    from plant import sources

    assert _runtime.PACKAGES == sources.PACKAGES == ("numerics", "plant", "controller")
