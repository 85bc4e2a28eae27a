"""The exported system in other SSP tools: libcosim (``libcosimpy``), Ecos
(``ecospy``), fmpy's ``simulate_ssp``, fmpy's container FMU and
fmu-manipulation-toolbox's container, and in this master.

A run is a :class:`Job` (the archive, stop time, macro step, the scalar
signals to record at every step, the parameters to read back) and gives a
:class:`Recording`: times, values, the parameters as the tool holds them,
and the wall time from loading the system to the end of the run.
:mod:`cosim.bench.side_by_side` runs each in a fresh process.

The tools exchange in two ways.  libcosim, Ecos, ``simulate_ssp`` and
fmu-manipulation-toolbox's container read every output after the step and
apply it at the next one (a zero-order hold); this master does the same
when no component is declared feedthrough.  fmpy's container copies the
connections in the order of the ``.ssd`` after each step, reading each
output then: with the connections in dependency order (the export writes
them so) a feedthrough output is computed from the inputs of the same step,
which is this master's default exchange.  :attr:`Peer.feedthrough` says
which one a tool reproduces.
"""
from __future__ import annotations

import tempfile
import time
import uuid
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from lxml import etree

from ..ssp import NS, PARAMETER_SET, SSD_NAME, load_ssp


@dataclass
class Job:
    """What to run: ``signals`` are scalars (``plant.r[1]``) recorded at every
    step; ``parameters`` maps names (``controller.a``) to their SSP type
    (``Real``, ``String``...) for a tool that can read them back."""

    ssp: str
    stop: float
    step: float
    signals: list[str] = field(default_factory=list)
    parameters: dict[str, str] = field(default_factory=dict)
    #: this master only: every component's feedthrough as declared (None) or forced
    feedthrough: bool | None = None
    #: a container FMU built from the archive, and its names of the signals
    prepared: str | None = None
    names: dict[str, str] = field(default_factory=dict)
    #: the project's FMUs, for runs that do not start from the archive
    fmu_dir: str | None = None

    @property
    def n_steps(self) -> int:
        return int(round(self.stop / self.step))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Recording:
    """What a run gave: ``values[i, j]`` is signal ``j`` at ``t[i]``;
    ``wall_s`` runs from loading the system to the end of the run,
    ``run_s`` is the stepping alone where the tool separates it."""

    t: np.ndarray
    values: np.ndarray
    wall_s: float
    run_s: float | None = None
    readback: dict[str, Any] = field(default_factory=dict)

    def signal(self, signals: list[str], name: str) -> np.ndarray:
        return self.values[:, signals.index(name)]


@dataclass(frozen=True)
class Peer:
    """An SSP tool: the module that must import, how to install it, the
    exchange of this master it reproduces, and how it runs a job (``prepare``
    builds what it loads from the archive, outside the timed run)."""

    name: str
    module: str
    install: str
    feedthrough: bool
    run: Callable[[Job], Recording]
    prepare: Callable[[Path, Path, float], tuple[Path, dict[str, str]]] | None = None


# -- this master ------------------------------------------------------------


def run_master(job: Job) -> Recording:
    """This master on the archive: the signals recorded at every step; with
    ``job.feedthrough`` False every component is taken as having none (the
    zero-order-hold exchange of the SSP tools)."""
    from ..master import Execution
    from ..scenario import apply_overrides

    t0 = time.perf_counter()
    sc = load_ssp(job.ssp)
    if job.feedthrough is not None:
        for c in sc.components:
            c.feedthrough = job.feedthrough
    sets: dict[str, Any] = {"experiment.stop": job.stop, "experiment.step": job.step,
                            "experiment.output_interval": job.step}
    if job.signals:
        sets["experiment.record"] = list(job.signals)
    sc = apply_overrides(sc, sets)
    res = Execution.from_scenario(sc).run()
    wall = time.perf_counter() - t0
    values = np.column_stack([res[s] for s in job.signals]) if job.signals else \
        np.empty((len(res.t), 0))
    comps = {c.name: c for c in sc.components}
    readback = {}
    for name in job.parameters:
        comp, var = name.split(".", 1)
        readback[name] = comps[comp].parameters.get(var, comps[comp].start.get(var))
    return Recording(res.t.copy(), values, wall, res.stats["loop_s"], readback)


# -- libcosim -----------------------------------------------------------------


def run_libcosim(job: Job) -> Recording:
    """libcosim's ``from_ssp_file``: the step from the archive's OSP
    annotation, each component's first parameter set; a time-series
    observer records.  A last-value observer reads the parameters back,
    only when asked: it reads every variable of every component at every
    step, which would be timed too."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    n = job.n_steps
    t0 = time.perf_counter()
    ex = CosimExecution.from_ssp_file(job.ssp)
    series = CosimObserver.create_time_series(buffer_size=n + 1)
    ex.add_observer(series)
    if job.parameters:
        last = CosimObserver.create_last_value()
        ex.add_observer(last)
    refs: dict[str, tuple[int, int]] = {}
    for name in [*job.signals, *job.parameters]:
        comp, var = name.split(".", 1)
        index = ex.slave_index_from_instance_name(comp)
        by_name = {v.name.decode(): v.reference for v in ex.slave_variables(index)}
        refs[name] = (index, by_name[var])
    for name in job.signals:
        series.start_time_series(*refs[name], CosimVariableType.REAL)
    t1 = time.perf_counter()
    ex.step(n)
    t2 = time.perf_counter()
    t = np.arange(1, n + 1) * job.step
    columns = []
    for name in job.signals:
        times, _, samples = series.time_series_real_samples(*refs[name], from_step=1,
                                                             sample_count=n)
        t = np.asarray(times, dtype=float) * 1e-9
        columns.append(samples)
    readback = {}
    for name, kind in job.parameters.items():
        index, ref = refs[name]
        read = last.last_string_values if kind == "String" else last.last_real_values
        value = read(index, [ref])[0]
        readback[name] = value.decode() if isinstance(value, bytes) else value
    values = np.column_stack(columns) if columns else np.empty((len(t), 0))
    return Recording(t, values, t2 - t0, t2 - t1, readback)


# -- Ecos ---------------------------------------------------------------------


def run_ecos(job: Job) -> Recording:
    """Ecos on the archive, initialized with the parameter set named
    :data:`~cosim.ssp.PARAMETER_SET` (without a name it applies none); a
    listener reads the signals after every step."""
    from ecospy.EcosSimulation import EcosSimulation, SimulationListener

    ids = [name.replace(".", "::", 1) for name in job.signals]
    rows: list[list[float]] = []
    t0 = time.perf_counter()
    sim = EcosSimulation(step_size=job.step, ssp_path=job.ssp)

    class Record(SimulationListener):
        def post(self, info: Any) -> None:
            rows.append([info.time, *(sim.get_real(i) for i in ids)])

    sim.add_listener("record", Record())
    sim.init(parameter_set=PARAMETER_SET)
    t1 = time.perf_counter()
    sim.step(job.n_steps)
    t2 = time.perf_counter()
    readback = {name: (sim.get_string if kind == "String" else sim.get_real)(
        name.replace(".", "::", 1)) for name, kind in job.parameters.items()}
    sim.terminate()
    data = np.array(rows, dtype=float).reshape(-1, len(ids) + 1)
    return Recording(data[:, 0], data[:, 1:], t2 - t0, t2 - t1, readback)


# -- fmpy's simulate_ssp ------------------------------------------------------


def fmpy_parameter_set(ssp: str | Path) -> Any:
    """The archive's parameter and start values as the one system-level set
    ``simulate_ssp`` takes (it reads no binding of the ``.ssd``), names
    ``component.variable``, without the String parameters it cannot set:
    each must equal the FMU's default, or the two simulators would not run
    the same system."""
    from fmpy import read_model_description
    from fmpy.ssp.ssd import Parameter, ParameterSet

    sc = load_ssp(ssp)
    kept = []
    for c in sc.components:
        defaults = None
        for var, value in {**c.parameters, **c.start}.items():
            name = f"{c.name}.{var}"
            if isinstance(value, str):
                if defaults is None:
                    md = read_model_description(c.fmu)
                    defaults = {v.name: v.start for v in md.modelVariables}
                if defaults[var] != value:
                    raise ValueError(
                        f"parameter {name} = {value!r}: fmpy.ssp cannot set String parameters "
                        f"and the FMU's default is {defaults[var]!r}, so fmpy would simulate "
                        f"another system; use the default or a simulator that sets strings")
                continue
            kind = ("Boolean" if isinstance(value, bool) else
                    "Integer" if isinstance(value, int) else "Real")
            kept.append(Parameter(name=name, type=kind, value=value))
    return ParameterSet(name=PARAMETER_SET, parameters=kept)


def run_simulate_ssp(job: Job) -> Recording:
    """fmpy's ``simulate_ssp`` with :func:`fmpy_parameter_set`.  It labels
    each row with the step's start time and holds the values at its end:
    the recording is put at the end times."""
    from fmpy.ssp.simulation import simulate_ssp

    ps = fmpy_parameter_set(job.ssp)
    t0 = time.perf_counter()
    rows = simulate_ssp(job.ssp, stop_time=job.stop, step_size=job.step, parameter_set=ps)
    wall = time.perf_counter() - t0
    t = rows["time"] + job.step
    values = np.column_stack([rows[s] for s in job.signals]) if job.signals else \
        np.empty((len(t), 0))
    given = {p.name: p.value for p in ps.parameters}
    return Recording(t, values, wall, None, {n: given.get(n) for n in job.parameters})


# -- container FMUs -----------------------------------------------------------


def fmpy_container(ssp: Path, workdir: Path, step: float) -> tuple[Path, dict[str, str]]:
    """fmpy's container FMU (``fmpy.container_fmu``) of the archive's system:
    the components, the connections in the ``.ssd``'s order, every parameter
    of the components' sets as a container parameter with that start value,
    every output as a container output named ``component.connector``.

    The container's runtime takes value reference ``k`` as its variable
    ``k - 1``, while fmpy's writer numbers them from 0: the model
    description is written with references from 1."""
    import attrs
    from fmpy.container_fmu import Configuration, write_configuration
    from fmpy.container_fmu.config import Connection
    from fmpy.model_description import (
        CoSimulation, DefaultExperiment, ModelDescription, write_model_description,
    )

    unpacked = workdir / "ssp"
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(unpacked)
    ssd = etree.parse(str(unpacked / SSD_NAME)).getroot()
    components, declared, mappings = _container_components(ssd, unpacked, workdir)

    def float64(comp: str, var: str) -> Any:
        return attrs.evolve(declared[comp][var], type="Float64")

    connections = [
        Connection(startElement=components[c.get("startElement")],
                   startConnectors=[float64(c.get("startElement"), c.get("startConnector"))],
                   endElement=components[c.get("endElement")],
                   endConnectors=[float64(c.get("endElement"), c.get("endConnector"))])
        for c in ssd.findall("ssd:System/ssd:Connections/ssd:Connection", NS)]
    token = f"{{{uuid.uuid4()}}}"
    md = ModelDescription(fmiVersion="2.0", modelName=ssd.get("name"), instantiationToken=token,
                          coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                                    fixedInternalStepSize=step),
                          defaultExperiment=DefaultExperiment(stepSize=str(step)),
                          modelVariables=list(mappings))
    config = Configuration(parallelDoStep=False, modelDescription=md,
                           components=list(components.values()), connections=connections,
                           variableMappings=mappings)
    return _zip_container(config, workdir / "container", write_model_description,
                          write_configuration), {}


def _container_components(ssd: Any, unpacked: Path, workdir: Path
                          ) -> tuple[dict[str, Any], dict[str, dict[str, Any]], dict[Any, list]]:
    """The container's components by name, their declared variables by name,
    and the container's variables (in order) mapped to what each exposes:
    every parameter of a component's sets, with its start value, and every
    output."""
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component
    from fmpy.model_description import ModelVariable

    components: dict[str, Any] = {}
    declared: dict[str, dict[str, Any]] = {}
    mappings: dict[Any, list[tuple[Any, Any]]] = {}

    def expose(name: str, type_: str, target: Any, **kw: Any) -> None:
        mappings[ModelVariable(name=name, type=type_, **kw)] = [target]

    for el in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NS):
        name = el.get("name")
        fmu = workdir / f"{name}.fmu"  # the container unpacks each under its file's stem
        fmu.write_bytes((unpacked / el.get("source")).read_bytes())
        md = read_model_description(str(fmu))
        comp = Component(name=name, filename=fmu, modelDescription=md)
        components[name] = comp
        declared[name] = {v.name: v for v in md.modelVariables}
        for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            ps = etree.parse(str(unpacked / b.get("source"))).getroot()
            for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
                kind = etree.QName(p[0]).localname
                expose(f"{name}.{p.get('name')}", kind, (comp, declared[name][p.get("name")]),
                       causality="parameter", variability="fixed", initial="exact",
                       start=p[0].get("value"))
        for c in el.findall("ssd:Connectors/ssd:Connector[@kind='output']", NS):
            expose(f"{name}.{c.get('name')}", "Real", (comp, declared[name][c.get("name")]),
                   causality="output", variability="continuous", initial="calculated")
    return components, declared, mappings


def _zip_container(config: Any, folder: Path, write_md: Callable, write_config: Callable) -> Path:
    """The container FMU's files (as ``fmpy.container_fmu.cli`` lays them
    out, references from 1), zipped."""
    import fmpy.container_fmu as cf

    for component in config.components:
        with zipfile.ZipFile(component.filename) as zf:
            zf.extractall(folder / "resources" / Path(component.filename).stem)
    for i, variable in enumerate(config.modelDescription.modelVariables):
        variable.valueReference = i + 1
    write_md(config.modelDescription, folder / "modelDescription.xml")
    write_config(config, folder / "resources" / "container.json")
    binary = Path(cf.__file__).parent / "binaries" / "x86_64-linux" / "container_fmu.so"
    (folder / "binaries" / "linux64").mkdir(parents=True)
    (folder / "binaries" / "linux64" / "container_fmu.so").write_bytes(binary.read_bytes())
    out = folder.with_suffix(".fmu")
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as zf:
        for f in sorted(folder.rglob("*")):
            if f.is_file():
                zf.write(f, f.relative_to(folder).as_posix())
    return out


def toolbox_container(ssp: Path, workdir: Path, step: float) -> tuple[Path, dict[str, str]]:
    """fmu-manipulation-toolbox's container of the archive (its SSP reader:
    components and connections; it exposes no parameter, so the components
    run with their FMUs' defaults).  It names a component's variables after
    the FMU file (``auvplant.r[1]``); returns the container and that name
    of each connector."""
    import logging

    from fmpy import read_model_description
    from fmu_manipulation_toolbox.assembly import Assembly

    logging.getLogger("fmu_manipulation_toolbox").setLevel(logging.ERROR)
    local = workdir / "system.ssp"
    local.write_bytes(Path(ssp).read_bytes())
    Assembly(local.name, fmu_directory=workdir, default_step_size=repr(step)).make_fmu()
    fmu = workdir / "system.fmu"
    exposed = {v.name for v in read_model_description(str(fmu)).modelVariables}
    ssd = etree.fromstring(zipfile.ZipFile(ssp).read(SSD_NAME))
    stems = {el.get("name"): Path(el.get("source")).stem.lower()
             for el in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    names = {}
    for el in ssd.findall("ssd:System/ssd:Elements/ssd:Component", NS):
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            own = f"{stems[el.get('name')]}.{c.get('name')}"
            if own in exposed:
                names[f"{el.get('name')}.{c.get('name')}"] = own
    return fmu, names


def run_container(job: Job) -> Recording:
    """A container FMU prepared from the archive, run by fmpy's
    ``simulate_fmu`` with a row at every step."""
    from fmpy import simulate_fmu

    names = [job.names.get(s, s) for s in job.signals]
    t0 = time.perf_counter()
    rows = simulate_fmu(job.prepared, stop_time=job.stop, step_size=job.step,
                        output_interval=job.step, output=names)
    wall = time.perf_counter() - t0
    values = np.column_stack([rows[n] for n in names]) if names else \
        np.empty((len(rows), 0))
    return Recording(np.asarray(rows["time"], dtype=float), values, wall)


PEERS = {p.name: p for p in (
    Peer("libcosim", "libcosimpy", "pip install libcosimpy", False, run_libcosim),
    Peer("ecos", "ecospy", "pip install ecospy, and libtbb12 (apt-get install libtbb12)",
         False, run_ecos),
    Peer("simulate_ssp", "fmpy.ssp.simulation", "pip install fmpy", False, run_simulate_ssp),
    Peer("fmpy-container", "fmpy.container_fmu", "pip install -U fmpy (0.3.32 has it)", True,
         run_container, fmpy_container),
    Peer("toolbox-container", "fmu_manipulation_toolbox",
         "pip install fmu-manipulation-toolbox", False, run_container, toolbox_container),
)}


def prepared_job(peer: Peer, job: Job, workdir: Path) -> Job:
    """The job with what the peer loads built from the archive (a container
    FMU), in a folder of its own under ``workdir``."""
    if peer.prepare is None:
        return job
    folder = Path(tempfile.mkdtemp(prefix=f"{peer.name}-", dir=workdir))
    fmu, names = peer.prepare(Path(job.ssp), folder, job.step)
    return Job(**{**job.as_dict(), "prepared": str(fmu), "names": names})
