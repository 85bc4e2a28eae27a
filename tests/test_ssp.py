"""SSP 1.0 interchange: export, schema validity, round trip, fmpy, bad input."""
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from cosim.master import Execution
from cosim.scenario import ScenarioError, apply_overrides, load_scenario
from cosim.ssp import PARAMETER_SET, SSD_NAME, SSPError, export_ssp, load_ssp, schema_errors, \
    ssv_member, validate_ssp

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
STOP = 0.1  # 500 macro steps of 0.2 ms


def _test3(fmu_dir, **sets):
    sc = load_scenario(SCENARIOS / "TEST3.toml", fmu_dir=fmu_dir)
    return apply_overrides(sc, {"experiment.stop": STOP, "experiment.output_interval": 2e-4,
                                **{f"experiment.{k}": v for k, v in sets.items()}})


def run(sc):
    return Execution(sc.components, sc.connections, sc.settings, sc.events).run()


@pytest.fixture(scope="module")
def exported(fmu_dir, tmp_path_factory):
    """TEST 3 exported, with the master's run of the scenario itself."""
    sc = _test3(fmu_dir)
    path = export_ssp(sc, tmp_path_factory.mktemp("ssp") / "TEST3.ssp")
    return path, run(sc)


NSMAP = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
         "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
         "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
         "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
#: the components of TEST 3 with parameters (the disturbance has none)
BOUND = ("trajectory", "controller", "actuator", "plant")


def test_exported_ssd_and_ssv_are_valid_ssp_1_0(exported):
    path, _ = exported
    ssvs = [ssv_member(c) for c in BOUND]
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        ssd = etree.fromstring(zf.read(SSD_NAME))
        ssv = {m: etree.fromstring(zf.read(m)) for m in ssvs}
    assert {SSD_NAME, *ssvs, "resources/AUVPlant.fmu", "resources/Actuator.fmu",
            "resources/SMController.fmu", "resources/Trajectory.fmu",
            "resources/Disturbance.fmu"} == names
    assert schema_errors(ssd, "ssd") == []
    assert all(schema_errors(s, "ssv") == [] for s in ssv.values())
    assert validate_ssp(path) == {SSD_NAME: [], **{m: [] for m in ssvs}}
    ns = NSMAP
    # 44 scalar connections: the 10 vector connections of TEST3.toml, element by element
    assert len(ssd.findall(".//ssd:Connection", ns)) == 3 * 4 + 13 + 6 + 6 + 6 + 1
    tau4 = ssd.find(".//ssd:Component[@name='actuator']/ssd:Connectors/"
                    "ssd:Connector[@name='tau[4]']", ns)
    assert tau4.get("kind") == "output" and tau4.find("ssc:Real", ns).get("unit") == "N.m"
    unit = ssd.find(".//ssd:Units/ssc:Unit[@name='N.m']/ssc:BaseUnit", ns)
    assert (unit.get("kg"), unit.get("m"), unit.get("s")) == ("1", "2", "-2")
    h1 = ssv[ssv_member("actuator")].find(".//ssv:Parameter[@name='H[1]']/ssv:Real", ns)
    assert float(h1.get("value")) == -2.0
    assert ssv[ssv_member("controller")].find(
        ".//ssv:Parameter[@name='attitude_reference']/ssv:String", ns).get("value") == "proposed"


def test_parameters_are_bound_per_component_in_one_named_set(exported):
    """libcosim and Ecos apply a parameter set bound to a component, with
    names relative to it, and skip one bound to the system: every set is
    on its component, and all have the one name Ecos is initialized with."""
    path, _ = exported
    with zipfile.ZipFile(path) as zf:
        ssd = etree.fromstring(zf.read(SSD_NAME))
        sets = {c: etree.fromstring(zf.read(ssv_member(c))) for c in BOUND}
    assert ssd.find("ssd:System/ssd:ParameterBindings", NSMAP) is None
    for el in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NSMAP):
        sources = [b.get("source") for b in el.findall("ssd:ParameterBindings/"
                                                        "ssd:ParameterBinding", NSMAP)]
        assert sources == ([ssv_member(el.get("name"))] if el.get("name") in BOUND else [])
    assert {s.get("name") for s in sets.values()} == {PARAMETER_SET}
    names = {c: [p.get("name") for p in s.findall(".//ssv:Parameter", NSMAP)]
             for c, s in sets.items()}
    assert names["controller"] == ["a", "b", "lambda", "k", "attitude_reference"]
    assert names["actuator"] == [f"H[{i}]" for i in range(1, 7)]


def test_the_step_is_written_where_libcosim_reads_it(exported):
    """libcosim takes the step from the OSP annotation (without one,
    from_ssp_file crashes); it walks the children of osp:Algorithm as
    algorithms, attributes included, so the namespace is declared on the
    root, not there ("Unknown algorithm: <xmlattr>")."""
    path, _ = exported
    text = zipfile.ZipFile(path).read(SSD_NAME).decode()
    ssd = etree.fromstring(text.encode())
    algo = ssd.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation"
                    "[@type='com.opensimulationplatform']/osp:Algorithm", NSMAP)
    assert [etree.QName(c).localname for c in algo] == ["FixedStepAlgorithm"]
    assert float(algo[0].get("baseStepSize")) == 2e-4
    assert ssd.nsmap["osp"] == NSMAP["osp"] and text.count("xmlns:osp") == 1  # on the root only


def test_connections_are_written_in_dependency_order(fmu_dir, tmp_path):
    """A tool that copies connections in the file's order after each step
    (fmpy's container) sees a feedthrough output computed from the inputs of
    the same step only when the connections into the feedthrough component
    come first: the export puts them first, whatever the scenario's order."""
    from conftest import scenario

    reversed_ = scenario(fmu_dir, stop=STOP)
    reversed_.connections = list(reversed(reversed_.connections))
    assert reversed_.connections[0] == "disturbance.delta -> plant.delta"
    path = export_ssp(reversed_, tmp_path / "reversed.ssp")
    ssd = etree.fromstring(zipfile.ZipFile(path).read(SSD_NAME))
    ends = [(c.get("startElement"), c.get("endElement"))
            for c in ssd.findall(".//ssd:Connection", NSMAP)]
    last_into_controller = max(i for i, (_, b) in enumerate(ends) if b == "controller")
    first_out_of_controller = min(i for i, (a, _) in enumerate(ends) if a == "controller")
    assert last_into_controller < first_out_of_controller
    assert ends[-6:] == [("controller", "actuator")] * 6


def _old_form(src: Path, dst: Path) -> Path:
    """The archive as this project exported it before: one parameter set
    bound to the system (``resources/parameters.ssv``, names
    ``component.variable``), no OSP step annotation."""
    with zipfile.ZipFile(src) as zin:
        ssd = etree.fromstring(zin.read(SSD_NAME))
        merged = etree.fromstring(zin.read(ssv_member("controller")))
        box = merged.find("ssv:Parameters", NSMAP)
        for p in list(box):
            box.remove(p)
        for el in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NSMAP):
            bindings = el.find("ssd:ParameterBindings", NSMAP)
            if bindings is None:
                continue
            own = etree.fromstring(zin.read(ssv_member(el.get("name"))))
            for p in own.findall("ssv:Parameters/ssv:Parameter", NSMAP):
                p.set("name", f"{el.get('name')}.{p.get('name')}")
                box.append(p)
            el.remove(bindings)
        system = ssd.find("ssd:System", NSMAP)
        top = etree.Element(f"{{{NSMAP['ssd']}}}ParameterBindings")
        etree.SubElement(top, f"{{{NSMAP['ssd']}}}ParameterBinding",
                         source="resources/parameters.ssv")
        system.insert(0, top)
        osp = ssd.find("ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation"
                       "[@type='com.opensimulationplatform']", NSMAP)
        osp.getparent().remove(osp)
        with zipfile.ZipFile(dst, "w") as zout:
            for info in zin.infolist():
                if info.filename.endswith(".ssv"):
                    continue
                data = etree.tostring(ssd) if info.filename == SSD_NAME else zin.read(info)
                zout.writestr(info, data)
            zout.writestr("resources/parameters.ssv", etree.tostring(merged))
    return dst


def test_reader_takes_the_old_system_level_form_and_the_new_one_alike(exported, tmp_path):
    path, _ = exported
    old = _old_form(path, tmp_path / "old.ssp")
    assert validate_ssp(old)["resources/parameters.ssv"] == []
    new_sc, old_sc = load_ssp(path), load_ssp(old)
    assert old_sc.settings == new_sc.settings
    assert [(c.name, c.parameters, c.start) for c in old_sc.components] == \
        [(c.name, c.parameters, c.start) for c in new_sc.components]
    assert {c.name: c.parameters for c in new_sc.components}["controller"] == {
        "a": 1200.0, "b": 1000.0, "lambda": 2.0, "k": 2.0, "attitude_reference": "proposed"}


def test_step_is_read_from_the_osp_annotation_alone(exported, tmp_path):
    """An .ssp written for libcosim carries the step only as OSP's
    FixedStepAlgorithm: that is the step this master takes from it."""
    path, _ = exported
    cosim = re.compile(r'step="0.0002" ')
    bad = _edited(path, tmp_path / "osp.ssp",
                  lambda t: cosim.sub("", t, 1).replace('baseStepSize="0.0002"',
                                                        'baseStepSize="0.0001"'))
    assert load_ssp(bad).settings.step == 1e-4


def test_round_trip_through_the_ssp_is_bit_identical(exported):
    """Same FMUs, same parameters, same connections in the same order: the
    master must produce the same bits."""
    path, ref = exported
    sc = load_ssp(path)
    assert sc.settings.stop == STOP and sc.settings.step == 2e-4
    res = run(sc)
    assert res.names == ref.names
    assert np.array_equal(res.data, ref.data)
    assert np.max(np.abs(ref["actuator.tau"][-1])) > 10.0  # something happened


def test_fmpy_simulate_ssp_runs_the_export_and_matches_the_master(exported):
    """fmpy's simulate_ssp is a Jacobi master that knows no feedthrough: it
    reads every output after doStep and applies it at the next step, labels
    each row with the step's start time, and starts with all inputs at 0.
    The master reproduces that exchange when the controller's feedthrough is
    declared false; the only remaining difference is fmpy's communication
    time (a running sum, a few ulps from k h), so r, quat, nu, tau agree to
    1e-12 (measured: 3e-20 m, 5e-20, 3e-18, 0).  fmpy reads cmd after doStep:
    the controller holds the cmd_k of its last inputs, so the twisting law (55)
    acts whole, b term included, one sample late."""
    from fmpy.ssp.simulation import simulate_ssp

    from cosim.bench.ssp import fmpy_parameter_set

    path, honoured = exported
    ps = fmpy_parameter_set(path)
    assert {p.name for p in ps.parameters} >= {"actuator.H[6]", "controller.a", "trajectory.T"}
    rows = simulate_ssp(str(path), stop_time=STOP, step_size=2e-4, parameter_set=ps)
    n = len(rows)
    assert n == round(STOP / 2e-4) and rows["time"][0] == 0.0
    sc = load_ssp(path)
    next(c for c in sc.components if c.name == "controller").feedthrough = False
    res = run(sc)

    def fm(signal):
        cols = [c for c in res.names if c.startswith(signal + "[")]
        return np.column_stack([rows[c] for c in cols])

    for signal in ("plant.r", "plant.quat", "plant.nu", "actuator.tau", "controller.cmd"):
        assert np.max(np.abs(fm(signal) - res[signal][1:n + 1])) < 1e-12, signal
    assert np.max(np.abs(res["actuator.tau"])) > 50.0
    # fmpy's loop: cmd_k = -a sign(sigma_k) - b sign(sigma_k - sigma_{k-1}), held
    a, b = 1200.0, 1000.0
    cmd, s = fm("controller.cmd"), fm("controller.sigma")
    law = -a * np.sign(s[2:]) - b * np.sign(s[2:] - s[1:-1])
    assert np.array_equal(cmd[2:], law)
    assert np.any(np.abs(cmd[2:]) == a - b) and np.any(np.abs(cmd[2:]) == a + b)
    # one sample later than the feedthrough exchange: 1.9 N apart (the law
    # without its b term, which these tools ran before, was tens of newtons off)
    late = np.max(np.abs(fm("actuator.tau") - honoured["actuator.tau"][1:n + 1]))
    assert 0.5 < late < 5.0


def _hand_written_ssd(actuator_source: str) -> str:
    """TEST 3 with an actuator FMU of choice, written without export_ssp."""
    ports = {"trajectory": [("r_d", 3), ("r_d_dot", 3), ("q_d", 4), ("omega_d", 3)],
             "plant": [("r", 3), ("quat", 4), ("nu", 6)]}
    conns, connectors = [], {n: [] for n in
                             ("trajectory", "disturbance", "controller", "actuator", "plant")}

    def join(a, b, port, n, port_b=None):
        for i in range(1, n + 1):
            x, y = f"{port}[{i}]", f"{port_b or port}[{i}]"
            connectors[a].append(f'<ssd:Connector name="{x}" kind="output"><ssc:Real/></ssd:Connector>')
            connectors[b].append(f'<ssd:Connector name="{y}" kind="input"><ssc:Real/></ssd:Connector>')
            conns.append(f'<ssd:Connection startElement="{a}" startConnector="{x}" '
                         f'endElement="{b}" endConnector="{y}"/>')

    for src, plist in ports.items():
        for port, n in plist:
            join(src, "controller", port, n)
    join("controller", "actuator", "cmd", 6)
    join("actuator", "plant", "tau", 6)
    join("disturbance", "plant", "delta", 6)
    sources = {"trajectory": "fmus/Trajectory.fmu", "disturbance": "fmus/Disturbance.fmu",
               "controller": "fmus/SMController.fmu", "actuator": actuator_source,
               "plant": "fmus/AUVPlant.fmu"}
    h = "".join(f'<ssv:Parameter name="H[{i}]"><ssv:Real value="-2.0"/></ssv:Parameter>'
                for i in range(1, 7))
    elements = []
    for name, src in sources.items():
        extra = ""
        if name == "actuator":
            extra = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
                     '<ssv:ParameterSet version="1.0" name="actuator"><ssv:Parameters>'
                     f'{h}</ssv:Parameters></ssv:ParameterSet></ssd:ParameterValues>'
                     '</ssd:ParameterBinding></ssd:ParameterBindings>')
        impl = ' implementation="CoSimulation"' if name == "actuator" else ""
        elements.append(f'<ssd:Component name="{name}" source="{src}"{impl}>\n<ssd:Connectors>'
                        + "\n".join(connectors[name]) + f"</ssd:Connectors>{extra}</ssd:Component>")
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="TEST3-C"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
<ssd:System name="TEST3-C">
<ssd:ParameterBindings>
  <ssd:ParameterBinding source="params/controller.ssv"/>
</ssd:ParameterBindings>
<ssd:Elements>
{chr(10).join(elements)}
</ssd:Elements>
<ssd:Connections>
{chr(10).join(conns)}
</ssd:Connections>
</ssd:System>
<ssd:DefaultExperiment startTime="0.0" stopTime="{STOP}"/>
</ssd:SystemStructureDescription>
"""


_CONTROLLER_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="controller"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
    <ssv:Parameter name="controller.a"><ssv:Real value="1200"/></ssv:Parameter>
    <ssv:Parameter name="controller.b"><ssv:Real value="1000"/></ssv:Parameter>
    <ssv:Parameter name="controller.attitude_reference"><ssv:String value="proposed"/></ssv:Parameter>
    <ssv:Parameter name="plant.solver"><ssv:String value="dopri5"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


def _unpacked(folder: Path, fmu_dir: Path, actuator: str) -> Path:
    (folder / "fmus").mkdir(parents=True)
    (folder / "params").mkdir()
    for n in ("AUVPlant", "Actuator", "SMController", "Trajectory", "Disturbance", "CActuator"):
        shutil.copy(fmu_dir / f"{n}.fmu", folder / "fmus")
    (folder / "params" / "controller.ssv").write_text(_CONTROLLER_SSV)
    ssd = folder / SSD_NAME
    ssd.write_text(_hand_written_ssd(actuator))
    return ssd


def test_hand_written_ssd_with_the_c_actuator_runs(fmu_dir, exported, tmp_path):
    """The C actuator integrates tau_dot = H tau + cmd exactly, the pythonfmu
    one with dopri5: over 0.1 s no switching instant moves, so the runs
    differ by rounding and ODE5's truncation only (the bounds of
    test_third_party_actuator_fmus_swap_in)."""
    _, ref = exported
    ssd = _unpacked(tmp_path, fmu_dir, "fmus/CActuator.fmu")
    assert validate_ssp(ssd) == {SSD_NAME: []}
    sc = load_ssp(ssd)
    act = next(c for c in sc.components if c.name == "actuator")
    assert act.interface == "co-simulation" and act.parameters["H[3]"] == -2.0
    ctrl = next(c for c in sc.components if c.name == "controller")
    assert ctrl.parameters == {"a": 1200.0, "b": 1000.0, "attitude_reference": "proposed"}
    sc = apply_overrides(sc, {"experiment.output_interval": 2e-4,
                              "experiment.record": ["actuator.tau", "plant.r", "plant.nu"]})
    res = run(sc)
    assert np.array_equal(res.t, ref.t)
    assert np.max(np.abs(res["actuator.tau"] - ref["actuator.tau"])) < 1e-9
    assert np.max(np.abs(res["plant.r"] - ref["plant.r"])) < 1e-12
    assert np.max(np.abs(res["plant.nu"] - ref["plant.nu"])) < 1e-12
    assert np.max(np.abs(res["actuator.tau"][-1])) > 10.0


# -- bad input ----------------------------------------------------------------


def _edited(src: Path, dst: Path, edit=None, drop=(), add=()) -> Path:
    """A copy of an archive with the SSD edited, members dropped or added."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            if info.filename in drop:
                continue
            data = zin.read(info)
            if info.filename == SSD_NAME and edit is not None:
                data = edit(data.decode()).encode()
            zout.writestr(info, data)
        for name, data in add:
            zout.writestr(name, data)
    return dst


def _line_of(text: str, needle: str) -> int:
    return text[:text.index(needle)].count("\n") + 1


def test_schema_error_names_file_line_and_element(exported, tmp_path):
    path, _ = exported
    needle = 'startConnector="r[2]"'
    bad = _edited(path, tmp_path / "bad.ssp", lambda t: t.replace(needle, 'startConnectr="r[2]"', 1))
    line = _line_of(zipfile.ZipFile(bad).read(SSD_NAME).decode(), 'startConnectr="r[2]"')
    with pytest.raises(SSPError, match=rf"bad.ssp!/SystemStructure.ssd:{line}: Element "
                       r"'ssd:Connection', attribute 'startConnectr': The attribute "
                       r"'startConnectr' is not allowed"):
        load_ssp(bad)


def test_dangling_connection_names_its_line(exported, tmp_path):
    path, _ = exported
    old = 'endElement="controller" endConnector="nu[6]"'
    bad = _edited(path, tmp_path / "bad.ssp",
                  lambda t: t.replace(old, 'endElement="controler" endConnector="nu[6]"'))
    line = _line_of(zipfile.ZipFile(bad).read(SSD_NAME).decode(), 'endElement="controler"')
    with pytest.raises(SSPError, match=rf"SystemStructure.ssd:{line}: <ssd:Connection "
                       r"startElement=\"plant\" startConnector=\"nu\[6\]\" .*dangling connection: "
                       r"no component 'controler' \(components: trajectory, disturbance"):
        load_ssp(bad)
    bad2 = _edited(path, tmp_path / "bad2.ssp",
                   lambda t: t.replace(old, 'endElement="controller" endConnector="nu[7]"'))
    with pytest.raises(SSPError, match=r"dangling connection: controller.nu\[7\]: component "
                       r"controller \(SMController\) has no variable 'nu\[7\]'"):
        load_ssp(bad2)


def test_missing_fmu_in_the_archive_names_the_component_and_its_line(exported, tmp_path):
    path, _ = exported
    bad = _edited(path, tmp_path / "bad.ssp", drop={"resources/Actuator.fmu"})
    line = _line_of(zipfile.ZipFile(bad).read(SSD_NAME).decode(), 'name="actuator"')
    with pytest.raises(SSPError, match=rf"SystemStructure.ssd:{line}: <ssd:Component "
                       r"name=\"actuator\".*source 'resources/Actuator.fmu' is not in the "
                       r"package \(it holds: SystemStructure.ssd, resources/AUVPlant.fmu"):
        load_ssp(bad)


def test_unknown_parameter_in_the_ssv_names_the_ssv_line(exported, tmp_path):
    path, _ = exported
    member = ssv_member("actuator")
    with zipfile.ZipFile(path) as zf:
        ssv = zf.read(member).decode().replace('"H[6]"', '"H[7]"')
    bad = _edited(path, tmp_path / "bad.ssp", drop={member}, add=[(member, ssv)])
    line = _line_of(ssv, '"H[7]"')
    with pytest.raises(SSPError, match=rf"resources/actuator.ssv:{line}: <ssv:Parameter "
                       r"name=\"H\[7\]\">: component actuator \(Actuator\) has no "
                       r"variable 'H\[7\]'"):
        load_ssp(bad)


#: members that leave the extraction folder: the name (``{abs}`` is a folder
#: of the test's own), why it is refused, and where the name points, relative
#: to the temporary folder the archive is extracted under (for the backslash,
#: where a Windows extractor would write it)
ESCAPES = {
    "parent": ("../evil.txt", "it climbs out with '..'", "evil.txt"),
    "past-root": ("resources/../../../evil.txt", "it climbs out with '..'", "../evil.txt"),
    "absolute": ("{abs}/evil.txt", "it is an absolute path", "../abs/evil.txt"),
    "backslash": ("..\\evil.txt", "it climbs out with '..'", "evil.txt"),
}


@pytest.mark.parametrize("case", ESCAPES)
def test_member_escaping_the_extraction_folder_is_refused_and_nothing_written(
        exported, tmp_path, monkeypatch, case):
    path, _ = exported
    member, why, lands = ESCAPES[case]
    tmp = tmp_path / "tmp"
    (tmp_path / "abs").mkdir()
    member = member.format(abs=tmp_path / "abs")
    landing = (tmp / lands).resolve()
    assert landing.is_relative_to(tmp_path)  # the test writes nowhere but its tmp_path
    bad = _edited(path, tmp_path / "bad.ssp", add=[(member, b"owned")])
    tmp.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(tmp))
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(SSPError, match=re.escape(f"archive member {member!r} would be written "
                                                 f"outside the extraction folder ({why})")):
        load_ssp(bad)
    assert not landing.exists()
    assert sorted(tmp_path.rglob("*")) == before  # not even the temporary folder


def test_symbolic_link_member_is_refused(exported, tmp_path):
    path, _ = exported
    link = zipfile.ZipInfo("resources/link")
    link.external_attr = (0o120777 << 16)
    bad = tmp_path / "bad.ssp"
    shutil.copy(path, bad)
    with zipfile.ZipFile(bad, "a") as zf:
        zf.writestr(link, "/etc/passwd")
    with pytest.raises(SSPError, match=r"'resources/link' would be written outside the "
                       r"extraction folder \(it is a symbolic link\)"):
        load_ssp(bad)


def test_extraction_stays_in_its_folder_and_is_removed_with_the_scenario(exported, tmp_path,
                                                                          monkeypatch):
    import gc

    path, _ = exported
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(tmp))
    sc = load_ssp(path)
    (folder,) = tmp.iterdir()
    assert {Path(c.fmu).parent for c in sc.components} == {folder / "resources"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp"]
    del sc
    gc.collect()
    assert list(tmp.iterdir()) == []


def test_ssp_command_exports_validates_and_reports_bad_input(fmu_dir, exported, tmp_path,
                                                              monkeypatch, capsys):
    from cosim.ssp import ssp_document
    from cosim.cli.ssp import main

    monkeypatch.setenv("AUV_FMU_DIR", str(fmu_dir))
    out = tmp_path / "t.ssp"
    assert main(["export", str(SCENARIOS / "TEST3.toml"), str(out),
                 "--set", "experiment.stop=0.01"]) == 0
    assert main(["validate", str(out)]) == 0
    assert "valid SSP 1.0" in capsys.readouterr().out
    bad = _edited(exported[0], tmp_path / "bad.ssp", drop={"resources/Actuator.fmu"})
    assert main(["validate", str(bad)]) == 2
    assert "resources/Actuator.fmu' is not in the package" in capsys.readouterr().err
    doc = ssp_document(out)
    assert doc["experiment"]["stop"] == 0.01 and len(doc["connections"]) == 44
    assert Path(doc["components"]["plant"]["fmu"]).is_file()


def test_scenario_file_refers_to_an_ssp_and_adds_settings_on_top(exported, tmp_path):
    path, _ = exported
    top = tmp_path / "on_top.toml"
    top.write_text(f'ssp = "{path}"\n[experiment]\nstop = 0.02\n'
                   '[components.controller.parameters]\na = 1500.0\n')
    sc = load_scenario(top)
    assert sc.settings.stop == 0.02
    assert {c.name: c for c in sc.components}["controller"].parameters["a"] == 1500.0
    res = run(sc)
    assert res.t[-1] == pytest.approx(0.02)
    assert np.max(np.abs(res["controller.cmd"])) == pytest.approx(2500.0)  # a + b
    missing = tmp_path / "missing.toml"
    missing.write_text('ssp = "nowhere.ssp"\n')
    with pytest.raises(ScenarioError, match=r"missing.toml:1: .*nowhere.ssp"):
        load_scenario(missing)
