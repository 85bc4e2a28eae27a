"""The loop's components as FMI 2.0 co-simulation FMUs (pythonfmu), and the
FMI 3.0 co-simulation versions of the same FMUs (:mod:`fmus.fmi3`).

One slave module per FMU (``auv2sm_plant``, ``auv2sm_actuator``,
``auv2sm_controller``, ``auv2sm_trajectory``, ``auv2sm_disturbance``): each is
a thin adapter mapping the port contract of docs/design.md section 4 onto
:mod:`plant` and :mod:`controller`.  :mod:`fmus.build` turns them into
``.fmu`` files, :mod:`fmus.benchmark` measures their call cost and
:mod:`fmus.hostenv` prints what a non-Python host needs to load them.
"""

#: the project's FMUs: model identifier -> slave module (unique top-level
#: names: pythonfmu FMUs share one interpreter and ``sys.modules``); the one
#: list the build, the scenario names and the tests read
FMUS = {
    "AUVPlant": "auv2sm_plant",
    "Actuator": "auv2sm_actuator",
    "SMController": "auv2sm_controller",
    "Trajectory": "auv2sm_trajectory",
    "Disturbance": "auv2sm_disturbance",
}
