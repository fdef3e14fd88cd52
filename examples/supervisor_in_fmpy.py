"""The supervisor FMU in your own fmpy loop, with your own plant: ``python supervisor_in_fmpy.py
[FMU]``.

The unfalsified supervisor is an ordinary FMI 2.0 Co-Simulation FMU: give it the measured
state eta, eta_d, eta_dd, the reference and the force your plant applied over the last step,
call doStep, read the force Tx..Tpsi. Here the plant is a few lines of numpy (the paper's
M eta_dd + D |eta_d| eta_d = T, RK4 at 1 ms with the force held over the step) and the
reference the paper's circle in closed form. Without an FMU argument the pythonfmu supervisor
is built into ``build/fmus`` first (``auvcosim build-fmus --kind python``; the C one in
``build/fmus-c`` runs the same way in any host).
"""

import sys
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

DOF = ("x", "y", "z", "psi")
M = np.array([100.0, 109.0, 125.0, 28.8])  # the plant: kg, kg, kg, kg m^2
D = np.array([10.0, 400.18, 10.0, 1.8])  # quadratic damping: N s^2/m^2 (N m s^2 for yaw)
H, STOP = 1e-3, 2.0


def reference(t):
    """The paper's circle: position, velocity, acceleration (x, y, z, psi)."""
    s, c = np.sin(t), np.cos(t)
    return (np.array([10 * s, 10 * c, 10.0, np.pi / 3]), np.array([10 * c, -10 * s, 0, 0]),
            np.array([-10 * s, -10 * c, 0, 0]))


def accel(v, force):
    return (force - D * np.abs(v) * v) / M


def rk4(eta, v, force, h):
    """One RK4 step of eta_d = v, v_d = accel(v, force) with the force held."""
    k1 = v, accel(v, force)
    k2 = v + h / 2 * k1[1], accel(v + h / 2 * k1[1], force)
    k3 = v + h / 2 * k2[1], accel(v + h / 2 * k2[1], force)
    k4 = v + h * k3[1], accel(v + h * k3[1], force)
    return (eta + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


if len(sys.argv) > 1:
    fmu = sys.argv[1]
else:
    from auvcosim.export import build_fmus

    fmu = str(build_fmus(Path("build/fmus"), models=["UnfalsifiedSupervisor"])
              ["UnfalsifiedSupervisor"])
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), instanceName="supervisor",
                  modelIdentifier=md.coSimulation.modelIdentifier)
slave.instantiate()
slave.setupExperiment(startTime=0.0)
slave.enterInitializationMode()
slave.exitInitializationMode()

inputs = ([*DOF] + [f"{d}_dot" for d in DOF] + [f"{d}_ddot" for d in DOF]
          + [f"{d}_des" for d in DOF] + [f"{d}_des_dot" for d in DOF]
          + [f"{d}_des_ddot" for d in DOF] + [f"T{d}_applied" for d in DOF])
in_refs = [vr[n] for n in inputs]
out_refs = [vr[f"T{d}"] for d in DOF]
eta, v = np.array([1.0, 1.0, 0.5, 0.1]), np.zeros(4)
force, a = np.zeros(4), accel(v, np.zeros(4))
steps = round(STOP / H)
for k in range(steps + 1):
    t = k * H  # never accumulated
    pos, vel, acc = reference(t)
    slave.setReal(in_refs, [*eta, *v, *a, *pos, *vel, *acc, *force])
    if k == steps:
        break
    force = np.array(slave.getReal(out_refs))  # T(t_k) from eta(t_k): feedthrough
    slave.doStep(currentCommunicationPoint=t, communicationStepSize=H)
    eta, v = rk4(eta, v, force, H)
    a = accel(v, force)  # the acceleration at the end of the step, with the force held
selected = slave.getInteger([vr["selected"]])[0]
slave.terminate()
slave.freeInstance()
print(f"t = {STOP:g} s: selected candidate {selected}, position error "
      f"{np.linalg.norm(pos - eta):.4g}; eta = {' '.join(repr(float(x)) for x in eta)}")
