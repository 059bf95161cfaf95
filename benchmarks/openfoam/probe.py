"""OpenFOAM's own kinetic-theory closures over a ramp of solids fraction (issue 22, item 4).

Builds a twoPhaseEulerFoam case in a temporary folder, runs it once per closure of each
family of OpenFOAM's kineticTheory model (radial, granularPressure, viscosity, conductivity,
frictionalStress) and twice with Johnson-Jackson wall conditions, reads back the fields the
model registers (gs0, kappa, lambda, nut, nuFric, Theta) and writes reference.json beside
this file.  FORMULAS.md states each closure as OpenFOAM computes it; check_formulas.py
re-evaluates those formulas on the stored inputs.

The "column" is N cubes of one cell each, apart from each other: no internal faces, so the
solids fraction of each cube stays where it was put (no phase-pressure flux between cells)
and the velocity gradient is set exactly by the boundary values, U = (S y, 0, 0) on every
face, giving grad U = S e_y e_x in every cube (Gauss linear over the cube's own faces).
Two time steps of 1e-9 s move Theta by less than 5e-6 relative; both steps are written at 17
digits and read back, so nothing relies on Theta not moving.

Usage:  python benchmarks/openfoam/probe.py     (exit 3 and one line if OpenFOAM is absent)
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOLVER = "twoPhaseEulerFoam"
PHASE = "particles"

# ramp of solids fraction: dilute to past alphaMinFriction and into alphaMax - alphaDeltaMin
ALPHA = [0.001, 0.01, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.48, 0.5, 0.51,
         0.53, 0.55, 0.57, 0.59, 0.6, 0.61, 0.62, 0.63, 0.64, 0.645]
THETA0 = 0.01          # uniform granular temperature Theta [m^2/s^2] at t = 0
SHEAR = 10.0           # dU_x/dy [1/s] imposed through the boundary values
CUBE = 0.01            # cube side h [m]
DT = 1e-9              # time step [s]

CONSTANTS = {
    "rho": 2500.0,             # particle (material) density [kg/m^3]
    "d": 3e-4,                 # particle diameter [m]
    "e": 0.9,                  # coefficient of restitution (particle-particle)
    "alphaMax": 0.65,          # packing limit (the paper's nu0)
    "alphaMinFriction": 0.5,   # onset of friction (the paper's nu_min)
    "residualAlpha": 1e-4,
    "maxNut": 1e100,           # lifted so that no nut or nuFric is capped
    "Fr": 0.05,                # JohnsonJackson(Schaeffer) Fr [kg/(m s^2)]
    "eta": 2.0,
    "p": 5.0,
    "phi": 28.5,               # internal friction angle [degrees]
    "alphaDeltaMin": 0.05,
    "L": 5e-4,                 # HrenyaSinclair length scale [m]
    "shear": SHEAR,
    "deltaT": DT,
    "cube": CUBE,
}

BASE = {
    "radialModel": "SinclairJackson",
    "granularPressureModel": "Lun",
    "viscosityModel": "Gidaspow",
    "conductivityModel": "Gidaspow",
    "frictionalStressModel": "JohnsonJackson",
}
FAMILIES = {
    "radialModel": ["CarnahanStarling", "LunSavage", "SinclairJackson"],
    "granularPressureModel": ["Lun", "SyamlalRogersOBrien"],
    "viscosityModel": ["Gidaspow", "Syamlal", "HrenyaSinclair", "none"],
    "conductivityModel": ["Gidaspow", "Syamlal", "HrenyaSinclair"],
    "frictionalStressModel": ["JohnsonJackson", "Schaeffer", "JohnsonJacksonSchaeffer"],
}
# which registered fields each family enters (from kineticTheoryModel.C::correct)
AFFECTS = {
    "radialModel": ["gs0", "nut", "lambda", "kappa"],
    "granularPressureModel": [],
    "viscosityModel": ["nut"],
    "conductivityModel": ["kappa"],
    "frictionalStressModel": ["nuFric", "nut"],
}
FIELDS = ["alpha", "Theta", "gs0", "kappa", "lambda", "nut", "nuFric"]
# Johnson-Jackson wall runs: (specularity coefficient, wall restitution coefficient)
WALLS = {"mixed": (0.5, 0.9), "fixedGradient": (0.5, 1.0)}
WALL = "jjWall"

HEADER = """FoamFile
{{
    version 2.0;
    format ascii;
    class {cls};
    object {obj};
}}
"""


def find_openfoam() -> dict | None:
    """The environment twoPhaseEulerFoam needs, or None where OpenFOAM is not installed."""
    if shutil.which(SOLVER) is None or shutil.which("blockMesh") is None:
        return None
    env = dict(os.environ)
    for etc in ("/usr/share/openfoam/etc", "/usr/lib/openfoam/etc"):
        if Path(etc, "bashrc").exists():
            env.setdefault("FOAM_ETC", etc)
            env.setdefault("WM_PROJECT_DIR", str(Path(etc).parent))
    env.setdefault("WM_PROJECT", "OpenFOAM")
    return env


def openfoam_version(env: dict) -> str:
    """The WM_PROJECT_VERSION of the installed etc/bashrc (and the Debian package version)."""
    version = "unknown"
    bashrc = Path(env.get("FOAM_ETC", ""), "bashrc")
    if bashrc.exists():
        m = re.search(r"^export WM_PROJECT_VERSION=(\S+)", bashrc.read_text(), re.M)
        version = m.group(1) if m else version
    try:
        deb = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "openfoam"],
                             capture_output=True, text=True, check=True).stdout
        version += f" (Debian openfoam {deb})"
    except (OSError, subprocess.CalledProcessError):
        pass
    return version


def write(case: Path, rel: str, cls: str, body: str) -> None:
    path = case / rel
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(HEADER.format(cls=cls, obj=path.name) + body)


def block_mesh(n: int, wall: bool) -> str:
    """n unit-cell cubes along x, 2h apart; all faces in 'walls' but the bottoms in jjWall."""
    h = CUBE
    verts, blocks, bottoms = [], [], []
    for i in range(n):
        x0 = 2.0 * h * i
        base = 8 * i
        for z in (0.0, h):
            for x, y in ((x0, 0.0), (x0 + h, 0.0), (x0 + h, h), (x0, h)):
                verts.append(f"({x!r} {y!r} {z!r})")
        blocks.append(f"hex ({' '.join(str(base + k) for k in range(8))}) (1 1 1) "
                      "simpleGrading (1 1 1)")
        bottoms.append(f"({base} {base + 1} {base + 5} {base + 4})")
    patches = ""
    if wall:
        patches = f"{WALL} {{ type wall; faces ({' '.join(bottoms)}); }}"
    return (f"convertToMeters 1;\nvertices ({' '.join(verts)});\nblocks ({' '.join(blocks)});\n"
            f"edges ();\nboundary ({patches});\n"
            "defaultPatch { name walls; type patch; }\n")


def kinetic_dict(models: dict) -> str:
    c = CONSTANTS
    jj = (f"Fr {c['Fr']}; eta {c['eta']}; p {c['p']}; phi {c['phi']}; "
          f"alphaDeltaMin {c['alphaDeltaMin']};")
    return f"""simulationType RAS;
RAS
{{
    RASModel kineticTheory;
    turbulence on;
    printCoeffs on;
    kineticTheoryCoeffs
    {{
        equilibrium off;
        e {c['e']};
        alphaMax {c['alphaMax']};
        alphaMinFriction {c['alphaMinFriction']};
        residualAlpha {c['residualAlpha']};
        maxNut {c['maxNut']};
        viscosityModel {models['viscosityModel']};
        conductivityModel {models['conductivityModel']};
        granularPressureModel {models['granularPressureModel']};
        frictionalStressModel {models['frictionalStressModel']};
        radialModel {models['radialModel']};
        JohnsonJacksonCoeffs {{ {jj} }}
        JohnsonJacksonSchaefferCoeffs {{ {jj} }}
        SchaefferCoeffs {{ phi {c['phi']}; }}
        HrenyaSinclairCoeffs {{ L {c['L']}; }}
    }}
}}
"""


def field_file(dims: str, internal: str, walls: str, jj: str | None) -> str:
    bc = f"    walls {{ {walls} }}\n"
    if jj is not None:
        bc += f"    {WALL} {{ {jj} }}\n"
    return f"dimensions {dims};\ninternalField {internal};\nboundaryField\n{{\n{bc}}}\n"


def nonuniform(kind: str, values: list[str]) -> str:
    return f"nonuniform List<{kind}> {len(values)} ({' '.join(values)})"


def read_points_faces(case: Path) -> tuple[list, list, dict]:
    mesh = case / "constant" / "polyMesh"
    pts = [tuple(map(float, m.groups())) for m in
           re.finditer(r"\(([-\d.eE+]+) ([-\d.eE+]+) ([-\d.eE+]+)\)", body(mesh / "points"))]
    faces = [tuple(map(int, m.group(1).split())) for m in
             re.finditer(r"\d+\(([\d ]+)\)", body(mesh / "faces"))]
    patches = {}
    for m in re.finditer(r"(\w+)\s*\{[^}]*?nFaces\s+(\d+);[^}]*?startFace\s+(\d+);",
                         body(mesh / "boundary")):
        patches[m.group(1)] = (int(m.group(3)), int(m.group(2)))
    return pts, faces, patches


def body(path: Path) -> str:
    """A file's text after its FoamFile header, comments dropped."""
    text = re.sub(r"//.*", "", path.read_text())
    return text.split("}", 1)[1] if text.lstrip().startswith("FoamFile") else text


def setup(case: Path, models: dict, wall: tuple[float, float] | None) -> None:
    n = len(ALPHA)
    c = CONSTANTS
    write(case, "system/blockMeshDict", "dictionary", block_mesh(n, wall is not None))
    write(case, "system/controlDict", "dictionary", f"""application {SOLVER};
startFrom startTime; startTime 0; stopAt endTime; endTime {2 * DT!r}; deltaT {DT!r};
writeControl timeStep; writeInterval 1; purgeWrite 0; writeFormat ascii;
writePrecision 17; writeCompression off; timeFormat general; timePrecision 6;
runTimeModifiable false; adjustTimeStep no;
functions
{{
    kineticFields
    {{
        type writeObjects;
        libs (utilityFunctionObjects);
        objects (gs0.{PHASE} kappa.{PHASE} lambda.{PHASE} nut.{PHASE} nuFric.{PHASE});
        writeOption anyWrite;
        writeControl timeStep;
        writeInterval 1;
    }}
    gradU
    {{
        type grad;
        libs (fieldFunctionObjects);
        field U.{PHASE};
        result gradU.{PHASE};
        writeControl timeStep;
        writeInterval 1;
    }}
}}
""")
    write(case, "system/fvSchemes", "dictionary", f"""ddtSchemes {{ default Euler; }}
gradSchemes {{ default Gauss linear; }}
divSchemes
{{
    default none;
    "div\\(phi,alpha.*\\)" Gauss vanLeer;
    "div\\(phir,alpha.*\\)" Gauss vanLeer;
    "div\\(alphaRhoPhi.*,U.*\\)" Gauss limitedLinearV 1;
    "div\\(phi.*,U.*\\)" Gauss limitedLinearV 1;
    "div\\(alphaRhoPhi.*,(h|e).*\\)" Gauss limitedLinear 1;
    "div\\(alphaRhoPhi.*,K.*\\)" Gauss limitedLinear 1;
    "div\\(alphaPhi.*,p\\)" Gauss limitedLinear 1;
    div(alphaRhoPhi.{PHASE},Theta.{PHASE}) Gauss limitedLinear 1;
    "div\\(\\(\\(\\(alpha.*nuEff.*" Gauss linear;
    "div\\(\\(\\(\\(thermo:rho.*" Gauss linear;
}}
laplacianSchemes {{ default Gauss linear uncorrected; bounded Gauss linear uncorrected; }}
interpolationSchemes {{ default linear; }}
snGradSchemes {{ default uncorrected; bounded uncorrected; }}
""")
    write(case, "system/fvSolution", "dictionary", """solvers
{
    "alpha.*" { nAlphaCorr 1; nAlphaSubCycles 1; smoothLimiter 0.1;
                implicitPhasePressure yes; solver smoothSolver; smoother symGaussSeidel;
                tolerance 1e-12; relTol 0; minIter 1; }
    "p_rgh.*" { solver PCG; preconditioner DIC; tolerance 1e-12; relTol 0; }
    "U.*" { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-12; relTol 0; minIter 1; }
    "(h|e).*" { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-12; relTol 0; minIter 1; }
    "Theta.*" { solver smoothSolver; smoother symGaussSeidel; tolerance 1e-10; relTol 0; minIter 1; }
}
PIMPLE { nOuterCorrectors 1; nCorrectors 1; nNonOrthogonalCorrectors 0; pRefCell 0; pRefValue 1e5; }
relaxationFactors { equations { ".*" 1; } }
""")
    write(case, "constant/g", "uniformDimensionedVectorField",
          "dimensions [0 1 -2 0 0 0 0];\nvalue (0 0 0);\n")
    write(case, f"constant/turbulenceProperties.{PHASE}", "dictionary",
          kinetic_dict(models))
    write(case, "constant/turbulenceProperties.air", "dictionary", "simulationType laminar;\n")
    write(case, "constant/phaseProperties", "dictionary", f"""phases ({PHASE} air);
{PHASE} {{ diameterModel constant; constantCoeffs {{ d {c['d']}; }}
           alphaMax {c['alphaMax']}; residualAlpha 1e-6; }}
air {{ diameterModel constant; constantCoeffs {{ d 1; }} residualAlpha 0; }}
blending {{ default {{ type none; continuousPhase air; }} }}
sigma ( ({PHASE} and air) 0 );
aspectRatio ();
drag ( ({PHASE} in air) {{ type GidaspowErgunWenYu; residualRe 1e-3;
                           swarmCorrection {{ type none; }} }} );
virtualMass (); heatTransfer ( ({PHASE} in air) {{ type RanzMarshall; residualAlpha 1e-3; }} );
lift (); phaseTransfer (); wallLubrication (); turbulentDispersion ();
pMin 10000;
""")
    thermo = """thermoType {{ type heRhoThermo; mixture pureMixture; transport const; thermo hConst;
              equationOfState {eos}; specie specie; energy sensibleInternalEnergy; }}
mixture {{ specie {{ molWeight {mw}; }} {rho} thermodynamics {{ Cp {cp}; Hf 0; }}
          transport {{ mu {mu}; Pr {pr}; }} }}
"""
    write(case, f"constant/thermophysicalProperties.{PHASE}", "dictionary",
          thermo.format(eos="rhoConst", mw=100, rho=f"equationOfState {{ rho {c['rho']}; }}",
                        cp=6000, mu=0, pr=1))
    write(case, "constant/thermophysicalProperties.air", "dictionary",
          thermo.format(eos="perfectGas", mw=28.9, rho="", cp=1007, mu=1.84e-5, pr=0.7))

    run(case, ["blockMesh"])
    pts, faces, patches = read_points_faces(case)

    def face_values(patch: str) -> str:
        start, count = patches[patch]
        vals = []
        for f in faces[start:start + count]:
            y = sum(pts[k][1] for k in f) / len(f)
            vals.append(f"({SHEAR * y!r} 0 0)")
        return nonuniform("vector", vals)

    cells_u = nonuniform("vector", [f"({SHEAR * CUBE / 2!r} 0 0)"] * n)
    jj_u = jj_theta = None
    if wall is not None:
        spec, e_wall = wall
        jj_u = (f"type JohnsonJacksonParticleSlip; specularityCoefficient {spec}; "
                "value uniform (0 0 0);")
        jj_theta = (f"type JohnsonJacksonParticleTheta; specularityCoefficient {spec}; "
                    f"restitutionCoefficient {e_wall}; value uniform {THETA0};")
    jj_zero = "type zeroGradient;" if wall is not None else None
    jj_calc = "type calculated; value uniform 0;" if wall is not None else None
    alpha = [repr(a) for a in ALPHA]
    write(case, f"0/alpha.{PHASE}", "volScalarField",
          field_file("[0 0 0 0 0 0 0]", nonuniform("scalar", alpha), "type zeroGradient;", jj_zero))
    write(case, "0/alpha.air", "volScalarField",
          field_file("[0 0 0 0 0 0 0]", nonuniform("scalar", [repr(1.0 - a) for a in ALPHA]),
                     "type zeroGradient;", jj_zero))
    for ph in (PHASE, "air"):
        u_jj = jj_u if ph == PHASE else (
            "type fixedValue; value uniform (0 0 0);" if wall is not None else None)
        write(case, f"0/U.{ph}", "volVectorField",
              field_file("[0 1 -1 0 0 0 0]", cells_u,
                         f"type fixedValue; value {face_values('walls')};", u_jj))
        write(case, f"0/T.{ph}", "volScalarField",
              field_file("[0 0 0 1 0 0 0]", "uniform 300", "type zeroGradient;", jj_zero))
    write(case, f"0/Theta.{PHASE}", "volScalarField",
          field_file("[0 2 -2 0 0 0 0]", f"uniform {THETA0}", "type zeroGradient;", jj_theta))
    write(case, f"0/nut.{PHASE}", "volScalarField",
          field_file("[0 2 -1 0 0 0 0]", "uniform 0", "type calculated; value uniform 0;", jj_calc))
    write(case, f"0/alphat.{PHASE}", "volScalarField",
          field_file("[1 -1 -1 0 0 0 0]", "uniform 0", "type calculated; value uniform 0;", jj_calc))
    write(case, "0/p", "volScalarField",
          field_file("[1 -1 -2 0 0 0 0]", "uniform 1e5", "type calculated; value uniform 1e5;",
                     "type calculated; value uniform 1e5;" if wall is not None else None))
    write(case, "0/p_rgh", "volScalarField",
          field_file("[1 -1 -2 0 0 0 0]", "uniform 1e5",
                     "type fixedFluxPressure; value uniform 1e5;",
                     "type fixedFluxPressure; value uniform 1e5;" if wall is not None else None))


def run(case: Path, cmd: list[str]) -> None:
    log = case / f"log.{cmd[0]}"
    with open(log, "w") as out:
        rc = subprocess.run(cmd + ["-case", str(case)], stdout=out, stderr=subprocess.STDOUT,
                            env=ENV).returncode
    if rc != 0:
        sys.exit(f"probe: {cmd[0]} failed (rc {rc}); its log: {log}\n"
                 + "\n".join(log.read_text().splitlines()[-25:]))


def read_field(path: Path, patch: str | None = None) -> dict:
    """internalField (or, with patch, every entry of that boundary patch) as lists of floats."""
    text = body(path)
    if patch is None:
        return {"internalField": values(text.split("internalField", 1)[1], len(ALPHA))}
    block = text.split("boundaryField", 1)[1]
    start = re.search(rf"\b{patch}\s*\{{", block).end()
    depth, end = 1, start
    while depth:
        depth += {"{": 1, "}": -1}.get(block[end], 0)
        end += 1
    entries = {}
    for m in re.finditer(r"(\w+)\s+((?:uniform|nonuniform)[^;]*);", block[start:end - 1]):
        entries[m.group(1)] = values(m.group(2), len(ALPHA))
    return entries


def values(text: str, n: int) -> list:
    text = text.strip()
    if text.startswith("uniform"):
        inner = text.split(None, 1)[1].split(";")[0].strip()
        v = [float(x) for x in inner.strip("()").split()]
        return [v[0] if len(v) == 1 else v] * n
    m = re.match(r"nonuniform\s+List<(\w+)>\s*(\d+)\s*\((.*?)\)\s*;?\s*$", text.split(";")[0]
                 + ";", re.S)
    kind, count, inner = m.group(1), int(m.group(2)), m.group(3)
    if kind == "scalar":
        out = [float(x) for x in inner.split()]
    else:
        out = [[float(x) for x in g.split()] for g in re.findall(r"\(([^()]*)\)", inner + ")")]
    assert len(out) == count, (kind, count, len(out))
    return out


def run_case(models: dict, wall: tuple[float, float] | None = None) -> dict:
    with tempfile.TemporaryDirectory(prefix="of_kinetic_") as tmp:
        case = Path(tmp)
        setup(case, models, wall)
        run(case, [SOLVER])
        times = sorted((p for p in case.iterdir() if re.fullmatch(r"[\d.e+-]+", p.name)
                        and float(p.name) > 0), key=lambda p: float(p.name))
        if len(times) != 2:
            sys.exit(f"probe: expected 2 written times, found {[t.name for t in times]}")
        prev, last = (read_step(t, wall is not None) for t in times)
        # kappa and both wall conditions are evaluated before the Theta solve of the last
        # step, with the cell Theta (and the wall's boundary fields) of the previous step
        last["previous"] = {"time": prev["time"], "Theta": prev["Theta"]}
        if wall is not None:
            last["previous"]["wall"] = prev["wall"]
        return {"models": dict(models), **last}


def read_step(t: Path, wall: bool) -> dict:
    """The fields written at one time: cell values, and the jjWall boundary values."""
    step = {"time": float(t.name)}
    for f in FIELDS:
        step[f] = read_field(t / f"{f}.{PHASE}")["internalField"]
    step["gradU"] = read_field(t / f"gradU.{PHASE}")["internalField"]
    if wall:
        step["U"] = read_field(t / f"U.{PHASE}")["internalField"]
        step["wall"] = {}
        for f in ("U", "Theta", "alpha", "gs0", "kappa", "nut", "nuFric"):
            patch = read_field(t / f"{f}.{PHASE}", WALL)
            # a zeroGradient patch (alpha) writes no value: its value is the cell's
            step["wall"][f] = patch.get("value", step.get(f))
    return step


def main() -> int:
    global ENV
    ENV = find_openfoam()
    if ENV is None:
        print("probe: skipped (OpenFOAM twoPhaseEulerFoam not installed; apt-get install openfoam)")
        return 3
    t0 = time.perf_counter()
    out = {"openfoam": openfoam_version(ENV), "solver": SOLVER, "phase": PHASE,
           "constants": CONSTANTS, "Theta0": THETA0, "base": BASE, "affects": AFFECTS,
           "families": {}, "walls": {}}
    for family, models in FAMILIES.items():
        out["families"][family] = {}
        for model in models:
            res = run_case({**BASE, family: model})
            out["families"][family][model] = res
            print(f"probe: {family:22s} {model:24s} done ({time.perf_counter() - t0:.1f} s)")
    for name, (spec, e_wall) in WALLS.items():
        res = run_case(BASE, (spec, e_wall))
        res.update(specularityCoefficient=spec, restitutionCoefficient=e_wall, deltaCoeff=2 / CUBE)
        out["walls"][name] = res
        print(f"probe: wall {name:17s} done ({time.perf_counter() - t0:.1f} s)")
    out["seconds"] = round(time.perf_counter() - t0, 1)
    (HERE / "reference.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"probe: wrote {HERE / 'reference.json'} in {out['seconds']} s")
    return 0


ENV: dict = {}

if __name__ == "__main__":
    sys.exit(main())
