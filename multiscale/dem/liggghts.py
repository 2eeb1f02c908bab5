"""Running the LIGGGHTS decks of ``dem_inputs/``: values in through ``-var``, outputs read back.

Python never writes deck text: it derives the numbers (radius classes, timestep,
shear rate, servo speed, step counts) from the scene and passes them to
``dem_inputs/in.pack`` and ``dem_inputs/in.shear``, which a user can also run by hand.
"""

from __future__ import annotations

import logging
import math
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from multiscale._subprocess import mpi_free_env
from multiscale.scene import Scene

__all__ = ["DemError", "DemPlan", "plan", "rayleigh_timestep", "run_deck", "DECKS"]

log = logging.getLogger(__name__)

DECKS = Path(__file__).resolve().parent.parent.parent / "dem_inputs"
#: Steps of each averaging segment of the grain angular velocity (accumulated rotation).
SEGMENT_STEPS = 500


class DemError(RuntimeError):
    """LIGGGHTS is missing, failed, or stopped before its end; the message holds its last log lines."""


def rayleigh_timestep(radius: float, density: float, youngs_modulus: float, poisson: float) -> float:
    """Rayleigh critical time step [s] of the smallest grain.

    dt_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)).
    Reference: Li, Y., Xu, Y. and Thornton, C. (2005), A comparison of discrete element simulations
    and experiments for 'sandpiles' composed of spherical particles, Powder Technol. 160, 219-228.
    """
    shear_modulus = youngs_modulus / (2 * (1 + poisson))
    return math.pi * radius * math.sqrt(density / shear_modulus) / (0.1631 * poisson + 0.8766)


def _primes(seed: int, count: int) -> list[int]:
    """``count`` primes above 10,000 picked by the scene seed (LIGGGHTS wants prime seeds)."""
    out, n = [], 10007 + (seed * 7919) % 1_000_000
    while len(out) < count:
        if n > 1 and all(n % p for p in range(2, int(n**0.5) + 1)):
            out.append(n)
        n += 2 if n % 2 else 1
    return out


@dataclass(frozen=True)
class DemPlan:
    """Numbers the decks need, derived from a scene (SI units)."""

    timestep: float
    critical_timestep: float
    shear_rate: float
    inertial_number: float
    box: tuple
    radii: tuple
    counts: tuple
    seeds: tuple
    servo_speed: float
    compress_steps: int
    relax_steps: int
    consolidate_steps: int
    shear_steps: tuple  # steps before each snapshot (multiples of SEGMENT_STEPS)
    snapshot_labels: tuple

    def pack_vars(self, scene: Scene, out: Path) -> dict:
        m = scene.material
        return {"deck_dir": DECKS, "out": out, "E": m.youngs_modulus, "nu": m.poisson, "e": m.restitution,
                "mu": m.friction, "rho": m.density, "dt": self.timestep, "skin": 0.1 * scene.specimen.d50,
                "seeds": self.seeds, "lx": self.box[0], "ly": self.box[1], "lz": self.box[2], "grow": 1.6,
                "radii": self.radii, "counts": self.counts, "damp": _damping(scene, self.timestep),
                "compress_steps": self.compress_steps, "relax_steps": self.relax_steps}

    def shear_vars(self, scene: Scene, packed: Path, out: Path) -> dict:
        m = scene.material
        return {"deck_dir": DECKS, "packed": packed, "out": out, "E": m.youngs_modulus, "nu": m.poisson,
                "e": m.restitution, "mu": m.friction, "dt": self.timestep, "skin": 0.1 * scene.specimen.d50,
                "d50": scene.specimen.d50, "sigma": scene.loading.normal_stress, "rate": self.shear_rate,
                "servo_speed": self.servo_speed, "consolidate": self.consolidate_steps, "seg": SEGMENT_STEPS,
                "snaps": self.snapshot_labels, "steps": self.shear_steps}


def _damping(scene: Scene, timestep: float) -> float:
    """Coefficient [kg/s] of the viscous drag ``-c v`` applied during compaction only: it takes the
    kinetic energy of a median grain away in about 300 steps, so the packing settles."""
    mass = scene.material.density * math.pi / 6 * scene.specimen.d50**3
    return mass / (300 * timestep)


def plan(scene: Scene) -> DemPlan:
    """Derive the deck parameters from a scene."""
    spec, mat, load = scene.specimen, scene.material, scene.loading
    radii, fractions = spec.grading()
    counts = [int(round(f * spec.grains)) for f in fractions]
    counts[-1] += spec.grains - sum(counts)  # exact total
    critical = rayleigh_timestep(min(radii), mat.density, mat.youngs_modulus, mat.poisson)
    dt = load.timestep_fraction * critical
    root = math.sqrt(mat.density / load.normal_stress)
    rate = load.strain_rate if load.strain_rate is not None else load.inertial_number / (spec.d50 * root)
    inertial = rate * spec.d50 * root
    box = scene.specimen_size()
    # servo speed: the platen's proportional answer to a stress error. Its stability limit scales
    # with sigma / sqrt(M rho), M = E^(2/3) sigma^(1/3) the Hertzian packing modulus: 2.5 times it
    # was measured stable on the tiny scene, 5.6 oscillates. The steady stress offset while the
    # specimen dilates is about (dilation rate) / servo; a dilation rate of 0.3 rate H is warned about.
    packing_modulus = mat.youngs_modulus ** (2 / 3) * load.normal_stress ** (1 / 3)
    servo = 2.5 * load.normal_stress / math.sqrt(packing_modulus * mat.density)
    offset = 0.3 * rate * box[2] / servo
    if offset > 0.05:
        log.warning("DEM: the normal stress may drift by about %.0f %% while the specimen dilates; lower "
                    "loading.inertial_number to stay within 5 %%", 100 * offset)
    wave_steps = box[2] / math.sqrt(packing_modulus / mat.density) / dt
    compress = int(max(20000, 200 * wave_steps))
    relax = int(max(5000, 50 * wave_steps))
    consolidate = SEGMENT_STEPS * max(20, int(math.ceil(100 * wave_steps / SEGMENT_STEPS)))
    steps, done = [], 0
    for strain in load.snapshot_strains:
        target = SEGMENT_STEPS * int(round(strain / (rate * dt) / SEGMENT_STEPS))
        steps.append(max(0, target - done))
        done = max(done, target)
    labels = tuple(f"{s:g}" for s in load.snapshot_strains)
    return DemPlan(timestep=dt, critical_timestep=critical, shear_rate=rate, inertial_number=inertial, box=box,
                   radii=tuple(radii), counts=tuple(counts), seeds=tuple(_primes(spec.seed, 3 * len(radii))),
                   servo_speed=servo, compress_steps=compress, relax_steps=relax, consolidate_steps=consolidate,
                   shear_steps=tuple(steps), snapshot_labels=labels)


def _format(value) -> list[str]:
    if isinstance(value, (list, tuple)):
        return [_format(v)[0] for v in value]
    if isinstance(value, float):
        return [repr(value)]
    return [str(value)]


def run_deck(deck: str, variables: dict, work: Path, ranks: int = 1, done_marker: str = "",
             executable: str = "liggghts") -> float:
    """Run ``dem_inputs/<deck>`` with ``-var`` values in ``work``; return the wall time [s].

    Raises
    ------
    DemError
        The binary is missing, LIGGGHTS exits non-zero, or its log lacks ``done_marker``.
    """
    binary = shutil.which(executable)
    if binary is None:
        raise DemError(f"LIGGGHTS ('{executable}') is not on PATH. Hint: sudo apt-get install liggghts, or "
                       "run scripts/install.sh")
    work = Path(work).resolve()  # LIGGGHTS runs with cwd = work: relative paths would point elsewhere
    work.mkdir(parents=True, exist_ok=True)
    logfile = work / f"{deck}.log"
    # screen output stays on stdout: LIGGGHTS aborts without flushing a screen file
    command = [binary, "-in", str(DECKS / deck), "-echo", "none", "-log", str(logfile)]
    for name, value in variables.items():
        command += ["-var", name, *_format(value)]
    if shutil.which("stdbuf"):  # unbuffered, so the error line survives LIGGGHTS's MPI_Abort
        command = ["stdbuf", "-o0", "-e0", *command]
    if ranks > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise DemError("run.dem_ranks > 1 needs mpirun (OpenMPI). Hint: apt-get install openmpi-bin")
        command = [mpirun, "-n", str(ranks), *command]
    env = mpi_free_env({"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                        "OMPI_MCA_btl_base_warn_component_unused": "0"})
    log.info("LIGGGHTS: %s (%d rank%s)", deck, ranks, "s" if ranks > 1 else "")
    log.debug("command: %s", " ".join(command))
    start = time.perf_counter()
    # LIGGGHTS may echo bytes of a broken input file: never let them turn an error into a decode error
    result = subprocess.run(command, cwd=work, env=env, capture_output=True, text=True, errors="replace",
                            stdin=subprocess.DEVNULL)
    seconds = time.perf_counter() - start
    (work / f"{deck}.screen").write_text(result.stdout + result.stderr)
    text = logfile.read_text(errors="replace") if logfile.is_file() else ""
    if result.returncode != 0 or (done_marker and done_marker not in text):
        output = text + "\n" + result.stdout + result.stderr
        errors = [line for line in output.splitlines() if line.startswith("ERROR")]
        lines = [line for line in (text or output).strip().splitlines() if line.strip()][-12:]
        tail = "\n".join(errors[:1] + [line for line in lines if line not in errors[:1]])
        what = f"exited with status {result.returncode}" if result.returncode else "stopped before its end"
        raise DemError(f"LIGGGHTS {deck} {what} (log {logfile}). Last lines:\n{tail}")
    return seconds
