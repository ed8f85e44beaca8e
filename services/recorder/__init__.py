"""The recorder: writes a run to one ``.rrd`` file (:mod:`services.recorder.rrd` is the only
module of the project that imports rerun).

It subscribes to truth, poses, events, status and the RSSI robot's inbox (``rx/<robot>``, read
only: the wire is the medium's, unchanged) and logs them on two timelines, ``sim_time`` (seconds
of simulated time) and ``tick``. Entity paths:

==========================================  ==================================================
``/world/beacons/<id>``                     Points3D, a beacon's true position, labelled; with
                                            AnyValues ``position`` (float64 x, y, z), ``role``
``/world/robots/<id>/truth``                Points3D, true position (every tick, sent in
                                            columns about once a second)
``/world/robots/<id>/truth/heading``        Arrows3D, true heading (same ticks)
``/world/robots/<id>/trail``                LineStrips3D, the last few seconds of path, at each fix
``/world/robots/<id>/estimate``             Points3D, each fix's estimated position (its z as
                                            estimated: the swarm is planar, the fix may not be)
``/world/robots/<id>/estimate/heading``     Arrows3D, each fix's estimated heading
``/world/robots/<id>/error``                LineStrips3D, truth to estimate, and an off-floor
                                            estimate's vertical drop to z = 0, at each fix
``/world/robots/<id>/uncertainty``          Ellipsoids3D, 2-sigma ellipse (fixes with covariance;
                                            a localizer without one gets none, and an event)
``/world/links``                            LineStrips3D, sender to receiver of every link that
                                            delivered data messages since the last status
``/fixes/<id>``                             AnyValues, every fix (failed ones too) as float64,
                                            the fields of :class:`~swarm.core.evaluate.FixRecord`
                                            (see :data:`FIX_FIELDS`); the row's ``tick`` is
                                            the fix's tick. ``swarm report`` rebuilds from it
``/tables/fixes``                           AnyValues, every fix rounded for reading (robot,
                                            index, error and estimate in cm, heading error in
                                            degrees, or why it failed): the Fixes table
``/metrics/error/<id>``                     Scalars, position error of each fix, metres
``/metrics/fixes/<id>``                     Scalars, fixes done so far (its slope is the fix rate)
``/metrics/rssi/<id>/ch<channel>``          Scalars, mean RSSI over every packet and receiver
                                            the RSSI robot (the first agent, or ``swarm recorder
                                            --rssi-robot``) heard on ``channel`` during a tick,
                                            in dB (10 log10 of the Webots model's linear power)
                                            or the log-distance model's dBm
``/metrics/packets/<id>/<sender>``          Scalars, packets the RSSI robot heard from each
                                            sender so far, once per second of sim time
``/metrics/messages/<receiver>/<sender>``   Scalars, data messages delivered on that link so
                                            far, at each status that saw it grow
``/metrics/rejections/<source>/<kind>``     Scalars, input the medium or a robot rejected, at the end
``/events``                                 TextLog: start, robots lost, finish, rejections, fixes
                                            failed, localizers without covariance
==========================================  ==================================================

The recording also holds a blueprint (:func:`~services.recorder.rrd.blueprint`), sent once the
first truth names the robots: a top-down map and a 3D view framed to the beacons and robots,
plots of error, fixes done, RSSI and packets heard, the event log and the table of fixes; every
robot in one colour everywhere (:mod:`services.recorder.drawing`).

All positions are in the beacons' global frame (A at the origin, B on +x).
"""

from services.recorder.drawing import robot_colours
from services.recorder.finalize import FINALIZE_TIMEOUT_S, finalize_recording, rerun_executable
from services.recorder.process import RSSI_UNITS, run_recorder
from services.recorder.rrd import (
    APP_ID,
    FIX_FIELDS,
    Recorder,
    Session,
    blueprint,
    fix_values,
    open_recording,
    read_session,
)

__all__ = [
    "APP_ID", "FINALIZE_TIMEOUT_S", "FIX_FIELDS", "RSSI_UNITS", "Recorder", "Session",
    "blueprint", "finalize_recording", "fix_values", "open_recording", "read_session", "rerun_executable",
    "robot_colours", "run_recorder",
]
