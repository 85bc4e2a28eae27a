"""The project's FMUs driven through fmpy alone, as a host drives them.

The kernel tests run it in processes of their own (a fresh host's, with
no path to this folder): they put this file's text at the head of their
scripts (:data:`SOURCE`), so it imports only the standard library and fmpy.
"""
import math
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


def inputs(ins, k):
    """The inputs ``ins`` (model variables) at step ``k``: sines of 10 for
    forces and disturbances, of 0.1 for the rest, the quaternions' scalar
    parts near 1."""
    vals = [math.sin(0.37 * k + i) * (10.0 if "tau" in v.name or "delta" in v.name else 0.1)
            for i, v in enumerate(ins)]
    for i, v in enumerate(ins):
        if v.name in ("quat[1]", "q_d[1]"):
            vals[i] += 1.0
    return vals


def co_simulate(fmu, name, steps, solver=None, substeps=1, logging=False):
    """``steps`` co-simulation steps of 0.2 ms of ``fmu`` (instance
    ``name``; the plant's ``solver`` and ``substeps`` set if given) with
    :func:`inputs` and, where it interpolates them, input derivatives of
    orders 1-3; every output and output derivative after each step, as
    hex floats."""
    md = read_model_description(fmu)
    ins = [v for v in md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate(loggingOn=logging)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if solver:
        s.setString([vr["solver"]], [solver])
        s.setInteger([vr["substeps"]], [substeps])
    s.exitInitializationMode()
    rows, t, h = [], 0.0, 2e-4
    derivs = md.coSimulation.maxOutputDerivativeOrder or 0
    for k in range(steps):
        if ins:
            s.setReal([v.valueReference for v in ins], inputs(ins, k))
            if md.coSimulation.canInterpolateInputs:
                for order in (1, 2, 3):
                    s.setRealInputDerivatives([v.valueReference for v in ins], [order] * len(ins),
                                              [math.cos(0.1 * k + order + i)
                                               for i in range(len(ins))])
        s.doStep(t, h)
        t += h
        row = s.getReal(outs)
        for order in range(1, derivs + 1):
            row += s.getRealOutputDerivatives(outs, [order] * len(outs))
        rows.append([float(x).hex() for x in row])
    s.terminate()
    s.freeInstance()
    return rows


if __name__ != "__main__":  # imported by a test (the scripts it heads have no file)
    #: this file's text, for the head of a script run in a process of its own
    SOURCE = Path(__file__).read_text()
