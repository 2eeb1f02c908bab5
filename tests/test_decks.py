"""The "Run by hand" command in each deck's header runs as written and makes what the header promises.

The commands are taken from the deck files themselves (the comment lines after ``Run by hand``,
``\\`` continuations joined) and run with ``bash -e`` in an empty folder that links
``dem_inputs/``, in.pack first (in.shear reads its packing). The header's grain counts are small
(the tiny scene's 1,500 grains), so both take about as long as its DEM.
"""

import os
import re
import shutil
import subprocess

import numpy as np
import pytest

from multiscale._subprocess import mpi_free_env

from conftest import ROOT

DECKS = ROOT / "dem_inputs"

pytestmark = pytest.mark.skipif(shutil.which("mpirun") is None or shutil.which("liggghts") is None,
                                reason="needs mpirun and liggghts (scripts/install.sh)")


def header_command(deck: str) -> str:
    """The shell command of a deck's ``Run by hand`` comment."""
    lines = (DECKS / deck).read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("# Run by hand")) + 1
    command = []
    for line in lines[start:]:
        text = line[1:].strip() if line.startswith("#") else ""
        command.append(text.rstrip("\\").strip())
        if not text.endswith("\\"):
            break
    return " ".join(command)


def test_headers_are_commands_for_these_decks():
    for deck in ("in.pack", "in.shear"):
        command = header_command(deck)
        assert f"liggghts -in dem_inputs/{deck}" in command and "-var deck_dir dem_inputs" in command, command
        # every -var the deck reads is given (a missing one stops LIGGGHTS with "Substitution for illegal variable")
        used = set(re.findall(r"\$\{(\w+)\}|\bv_(\w+)", (DECKS / deck).read_text())) - {("", "")}
        given = set(re.findall(r"-var (\w+)", command))
        defined = set(re.findall(r"^variable\s+(\w+)", (DECKS / deck).read_text() + (DECKS / "settings.in").read_text(),
                                 re.M))
        missing = {a or b for a, b in used} - given - defined
        assert not missing, f"{deck}: the header gives no -var {sorted(missing)}"


def header_values(deck: str) -> dict:
    """``-var`` values of a deck's header command, by name (a list of words each)."""
    words = header_command(deck).split()
    starts = [k for k, w in enumerate(words) if w == "-var"] + [len(words)]
    return {words[a + 1]: words[a + 2:b] for a, b in zip(starts, starts[1:])}


def test_header_values_are_the_plan_of_the_tiny_scene():
    """The header's numbers are what multiscale.dem.liggghts.plan gives the tiny scene (to the header's
    4 significant digits; integers, seeds and labels exactly), so that a run by hand shears like the
    pipeline's tiny run (a servo of an older plan let the platen stress stray by 15-22 %)."""
    from multiscale import scene
    from multiscale.dem import liggghts

    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    plan = liggghts.plan(tiny)
    wanted = {"in.pack": plan.pack_vars(tiny, DECKS), "in.shear": plan.shear_vars(tiny, DECKS, DECKS)}
    for deck, variables in wanted.items():
        given = header_values(deck)
        for name, value in variables.items():
            if name in ("deck_dir", "out", "packed"):
                continue
            values = value if isinstance(value, tuple) else (value,)
            assert len(given[name]) == len(values), (deck, name, given[name], values)
            for word, v in zip(given[name], values):
                if isinstance(v, float):
                    assert float(word) == pytest.approx(v, rel=5e-4), (deck, name, word, v)
                else:
                    assert word == str(v), (deck, name, word, v)


def test_hand_script_gives_liggghts_the_runs_values(tmp_path):
    """DIR/dem/shear/in.shear.sh, started from another folder, hands LIGGGHTS (a stub that records its
    arguments) exactly the run's -var values, with the run's packing found beside the script even after
    the run's folder is renamed, and its outputs and log in the folder it is started from."""
    from multiscale import scene
    from multiscale.dem import liggghts

    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    plan = liggghts.plan(tiny)
    work = tmp_path / ".tmp-dem-1" / "shear"
    variables = plan.shear_vars(tiny, work.parent / "pack" / "packed.data", work)
    work.mkdir(parents=True)
    (work.parent / "pack").mkdir()
    (work.parent / "pack" / "packed.data").write_text("a packing")
    (work / "in.shear.sh").write_text(liggghts.hand_script("in.shear", variables, work, ranks=2))
    (tmp_path / ".tmp-dem-1").rename(tmp_path / "dem")  # as the engine commits a finished stage
    stub = tmp_path / "bin"
    stub.mkdir()
    (stub / "liggghts").write_text('#!/bin/sh\nprintf "%s\\n" "$@" > args.txt\n')
    (stub / "mpirun").write_text('#!/bin/sh\necho "$1 $2" > mpirun.txt\nshift 2\nexec "$@"\n')
    for f in stub.iterdir():
        f.chmod(0o755)
    mine = tmp_path / "mine"
    mine.mkdir()
    env = {**os.environ, "PATH": f"{stub}:{os.environ['PATH']}"}
    subprocess.run(["sh", str(tmp_path / "dem" / "shear" / "in.shear.sh")], cwd=mine, env=env, check=True)
    args = (mine / "args.txt").read_text().splitlines()
    assert (mine / "mpirun.txt").read_text().split() == ["-np", "2"]
    assert args[:4] == ["-in", str(DECKS / "in.shear"), "-log", "in.shear.log"]
    packed = args.index("packed") + 1
    assert os.path.samefile(args[packed], tmp_path / "dem" / "pack" / "packed.data")
    variables.update(out=".", packed=args[packed])
    assert args[4:] == liggghts.deck_args("in.shear", variables)
    # started by a relative path with CDPATH set (cd then prints the folder it went to): the same run
    (mine / "run").symlink_to(tmp_path / "dem")
    (tmp_path / "elsewhere" / "run" / "shear").mkdir(parents=True)
    subprocess.run(["sh", "run/shear/in.shear.sh"], cwd=mine, env={**env, "CDPATH": str(tmp_path / "elsewhere")},
                   check=True)
    again = (mine / "args.txt").read_text().splitlines()
    assert os.path.samefile(again[packed], tmp_path / "dem" / "pack" / "packed.data")


def run(command, cwd):
    env = mpi_free_env({"OMPI_MCA_btl_base_warn_component_unused": "0"})
    if os.geteuid() == 0:  # CI and containers run as root, which OpenMPI refuses unless told
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    done = subprocess.run(["bash", "-e", "-c", command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=1500)
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}{done.stderr[-3000:]}"


def test_header_commands_run_as_written(tmp_path):
    (tmp_path / "dem_inputs").symlink_to(DECKS)
    run(header_command("in.pack"), tmp_path)
    pack = tmp_path / "runs" / "pack"
    assert (pack / "packed.data").is_file() and (pack / "packed.dump").is_file()
    log = (pack / "in.pack.log").read_text()
    for phase in ("compacted", "relaxed"):
        assert re.search(rf"^MULTISCALE {phase} at step \d+ pressure \S+", log, re.M), phase
    dump = (pack / "packed.dump").read_text().splitlines()
    counts = sum(int(c) for c in header_values("in.pack")["counts"])
    assert int(dump[dump.index("ITEM: NUMBER OF ATOMS") + 1]) == counts == 1500  # the header's, tiny's

    command = header_command("in.shear")
    run(command, tmp_path)
    shear = tmp_path / "runs" / "shear"
    assert (shear / "curves.txt").is_file() and (shear / "omega_avg.dump").is_file()
    # the servo holds the normal stress as in the pipeline's tiny run (0.5 % there, 0.6 % here; the
    # header's older servo values strayed by 15-22 %)
    curves = np.loadtxt(shear / "curves.txt")
    sigma = float(header_values("in.shear")["sigma"][0])
    assert np.abs(curves[curves[:, 2] > 0, 3] / sigma - 1).max() < 0.03
    labels = re.search(r"-var snaps ((?:[\d.]+ ?)+)", command).group(1).split()
    assert len(labels) == 3
    for label in labels:  # the deck names each snapshot by its -var snaps word
        assert (shear / f"snap_{label}_particles.dump").is_file() and (shear / f"snap_{label}_contacts.dump").is_file()
    assert not (tmp_path / "log.liggghts").exists()  # -log names the log: nothing lands in the current folder


def test_shear_deck_refuses_an_affine_start_other_than_0_or_1(tmp_path):
    """``-var affine_start`` is checked before the deck reads anything: one line naming it, a non-zero exit."""
    done = subprocess.run(["liggghts", "-in", str(DECKS / "in.shear"), "-var", "affine_start", "2", "-screen",
                           "screen.txt", "-log", "log.txt"], cwd=tmp_path, env=mpi_free_env(), capture_output=True,
                          text=True, timeout=60)
    assert done.returncode != 0
    # LIGGGHTS 3.8 writes stray bytes after an ERROR line (its message buffer): not UTF-8 every time
    assert "affine_start = 2: allowed: 0 or 1" in (tmp_path / "screen.txt").read_text(errors="replace")


#: Two grains of 10 mm in an empty box under the decks' own contact settings (settings.in): one
#: LIGGGHTS run, the contact force and the grains' velocities dumped at its last step.
TWO_GRAINS = """atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region box block -0.05 0.05 -0.05 0.05 -0.05 0.05 units box
create_box 1 box
include {settings}
create_atoms 1 single 0.0 0.0 0.0 units box
create_atoms 1 single ${{gap}} 0.0 0.0 units box
set atom 1 diameter 0.01 density 2650
set atom 2 diameter 0.01 density 2650
group one id 1
group two id 2
{motion}
compute pairs all pair/gran/local pos id force
dump c all local ${{every}} contacts.dump c_pairs[10] c_pairs[11] c_pairs[12]
dump p all custom ${{steps}} grains.dump id vx
run ${{steps}}
"""
#: The grains approach each other along x and move freely (a collision).
COLLIDE = "velocity one set ${v} 0 0 units box\nvelocity two set -${v} 0 0 units box\nfix integr all nve/sphere"
#: Grain 2 slides along y at ${v}, grain 1 stays put (no integration): a tangential spring's load.
SLIDE = "fix slide two move linear 0.0 ${v} 0.0"


def _two_grains(tmp_path, gap: float, v: float, steps: int, youngs=5e8, poisson=0.25, restitution=0.5,
                motion: str = COLLIDE, every: int | None = None):
    """LIGGGHTS on :data:`TWO_GRAINS`: ({step: the contact forces} every ``every`` steps from 0, the grains'
    vx at the last step)."""
    from multiscale.dem.io import read_dump

    (tmp_path / "in.two").write_text(TWO_GRAINS.format(settings=DECKS / "settings.in", motion=motion))
    values = {"E": youngs, "nu": poisson, "e": restitution, "friction_now": 0.5, "dt": 1e-7, "skin": 1e-3,
              "gap": gap, "v": v, "steps": steps, "every": every or steps}
    command = ["liggghts", "-in", "in.two", "-screen", "screen.txt", "-log", "log.txt"]
    for name, value in values.items():
        command += ["-var", name, repr(value)]
    done = subprocess.run(command, cwd=tmp_path, env=mpi_free_env(), capture_output=True, timeout=120)
    assert done.returncode == 0, (tmp_path / "screen.txt").read_text(errors="replace")[-2000:]
    every = every or steps
    forces = {step: read_dump(tmp_path / "contacts.dump", timestep=step)[1] for step in range(0, steps + 1, every)}
    _, grains, _ = read_dump(tmp_path / "grains.dump")
    return forces, grains[np.argsort(grains[:, 0]), 1]


@pytest.mark.skipif(shutil.which("liggghts") is None, reason="needs LIGGGHTS")
@pytest.mark.parametrize("overlap,poisson", [(1e-5, 0.25), (4e-5, 0.25), (1e-5, 0.45)])
def test_the_decks_contacts_are_hertz_s_law(tmp_path, overlap, poisson):
    # two grains of radius R at rest pressed by delta: F = (4/3) E* sqrt(R*) delta^(3/2), E* = E / (2 (1 - nu^2))
    # and R* = R / 2 for equal grains (Hertz 1882; Johnson 1985, ch. 4), the E* the Rayleigh step and the
    # overlap check take; LIGGGHTS's dump writes 6 digits (measured 0.562183 N for 0.562183)
    forces = _two_grains(tmp_path, 0.01 - overlap, 0.0, 1, poisson=poisson)[0][0]  # step 0: before a step damps it
    hertz = 4 / 3 * 5e8 / (2 * (1 - poisson**2)) * np.sqrt(0.0025) * overlap**1.5
    assert forces.shape == (1, 3) and forces[0, 0] == pytest.approx(-hertz, rel=2e-6)  # on grain 1, along -x
    assert np.all(forces[0, 1:] == 0)


@pytest.mark.skipif(shutil.which("liggghts") is None, reason="needs LIGGGHTS")
@pytest.mark.parametrize("restitution", [0.2, 0.9])
def test_a_head_on_collision_rebounds_with_the_scene_s_restitution(tmp_path, restitution):
    # grains closing at 0.02 m/s from 1 um apart, apart again after the Hertz contact time (about 0.5 ms):
    # their velocity of separation over that of approach is the restitution set (measured 0.19996, 0.89999
    # and 0.499985 at 0.5: the damping of LIGGGHTS's hertz model is derived from e for this law)
    _, vx = _two_grains(tmp_path, 0.010001, 0.01, 12000, restitution=restitution)
    assert (vx[1] - vx[0]) / 0.02 == pytest.approx(restitution, rel=1e-3)


@pytest.mark.skipif(shutil.which("liggghts") is None, reason="needs LIGGGHTS")
def test_a_sliding_contact_loads_mindlin_s_tangential_spring(tmp_path):
    # at a fixed overlap delta, grain 2 slid along y at v loads the tangential spring by k_t v per second,
    # k_t = 8 G* sqrt(R* delta), G* = G / (2 (2 - nu)), G = E / (2 (1 + nu)) (Mindlin 1949; Johnson 1985, ch. 7),
    # below Coulomb's limit (0.04-0.08 N against 0.28 N here); the force's rise from 0.5 to 1 ms leaves out
    # the constant damping of the constant slip rate: measured 7.8e-4 below k_t v t
    v, overlap, poisson = 1e-3, 1e-5, 0.25
    forces, _ = _two_grains(tmp_path, 0.01 - overlap, v, 10000, poisson=poisson, motion=SLIDE, every=5000)
    half, full = forces[5000], forces[10000]
    shear = 5e8 / (2 * (1 + poisson)) / (2 * (2 - poisson))
    stiffness = 8 * shear * np.sqrt(0.0025 * overlap)
    assert 0 < half[0, 1] < full[0, 1] < 0.5 * abs(full[0, 0])  # sticking, not sliding
    assert full[0, 1] - half[0, 1] == pytest.approx(stiffness * v * 5e-4, rel=2e-3)
