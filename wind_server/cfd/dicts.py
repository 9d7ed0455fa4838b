"""OpenFOAM v1912 dictionaries of the two solver stages (text only; no I/O).

Stage 1 (steady start): simpleFoam, SIMPLEC, ``bounded Gauss upwind`` for U, k and epsilon, relaxation U 0.9 and
k/epsilon 0.7. Stage 2 (ground truth): pimpleFoam, Euler, ``Gauss linearUpwind grad(U)``, ``limitedLinear 1`` for
k/epsilon, maxCo 1, PISO with 2 correctors, ``fieldAverage`` of U, p, k. All times in seconds.
"""

from __future__ import annotations


def foam_header(cls: str, obj: str, location: str | None = None) -> str:
    loc = f"    location    \"{location}\";\n" if location else ""
    return ("FoamFile\n{\n    version     2.0;\n    format      ascii;\n"
            f"    class       {cls};\n{loc}    object      {obj};\n}}\n\n")


def control_dict_steady(end_iter: int, write_interval: int, write_precision: int) -> str:
    return foam_header("dictionary", "controlDict", "system") + f"""application     simpleFoam;
startFrom       latestTime;
startTime       0;
stopAt          endTime;
endTime         {end_iter};
deltaT          1;
writeControl    timeStep;
writeInterval   {write_interval};
purgeWrite      0;
writeFormat     ascii;
writePrecision  {write_precision};
writeCompression off;
timeFormat      general;
timePrecision   10;
runTimeModifiable false;
"""


def control_dict_urans(end_s: float, write_interval_s: float, dt0_s: float, max_co: float, t_avg_start_s: float,
                       write_precision: int) -> str:
    return foam_header("dictionary", "controlDict", "system") + f"""application     pimpleFoam;
startFrom       startTime;
startTime       0;
stopAt          endTime;
endTime         {end_s!r};
deltaT          {dt0_s!r};
writeControl    adjustableRunTime;
writeInterval   {write_interval_s!r};
purgeWrite      0;
writeFormat     ascii;
writePrecision  {write_precision};
writeCompression off;
timeFormat      general;
timePrecision   10;
runTimeModifiable false;
adjustTimeStep  yes;
maxCo           {max_co!r};
maxDeltaT       1e6;

functions
{{
    fieldAverage1
    {{
        type            fieldAverage;
        libs            ("libfieldFunctionObjects.so");
        writeControl    writeTime;
        timeStart       {t_avg_start_s!r};
        restartOnRestart false;
        fields
        (
            U {{ mean on; prime2Mean off; base time; }}
            p {{ mean on; prime2Mean off; base time; }}
            k {{ mean on; prime2Mean off; base time; }}
        );
    }}
}}
"""


_COMMON_SCHEMES = """gradSchemes      { default Gauss linear; }
laplacianSchemes { default Gauss linear corrected; }
interpolationSchemes { default linear; }
snGradSchemes    { default corrected; }
wallDist         { method meshWave; }
"""


def fv_schemes_steady() -> str:
    return foam_header("dictionary", "fvSchemes", "system") + """ddtSchemes       { default steadyState; }
divSchemes
{
    default         none;
    div(phi,U)      bounded Gauss upwind;
    div(phi,k)      bounded Gauss upwind;
    div(phi,epsilon) bounded Gauss upwind;
    div((nuEff*dev2(T(grad(U))))) Gauss linear;
}
""" + _COMMON_SCHEMES


def fv_schemes_urans() -> str:
    return foam_header("dictionary", "fvSchemes", "system") + """ddtSchemes       { default Euler; }
divSchemes
{
    default         none;
    div(phi,U)      Gauss linearUpwind grad(U);
    div(phi,k)      Gauss limitedLinear 1;
    div(phi,epsilon) Gauss limitedLinear 1;
    div((nuEff*dev2(T(grad(U))))) Gauss linear;
}
""" + _COMMON_SCHEMES


def fv_solution_steady() -> str:
    return foam_header("dictionary", "fvSolution", "system") + """solvers
{
    p
    {
        solver          GAMG;
        smoother        GaussSeidel;
        tolerance       1e-06;
        relTol          0.05;
    }
    "(U|k|epsilon)"
    {
        solver          smoothSolver;
        smoother        symGaussSeidel;
        tolerance       1e-07;
        relTol          0.1;
    }
}

SIMPLE
{
    consistent      yes;
    nNonOrthogonalCorrectors 0;
    residualControl
    {
        p               1e-4;
        U               1e-4;
        "(k|epsilon|omega)" 1e-4;
    }
}

relaxationFactors
{
    equations
    {
        U               0.9;
        "(k|epsilon)"   0.7;
    }
}
"""


def fv_solution_urans(n_correctors: int) -> str:
    return foam_header("dictionary", "fvSolution", "system") + f"""solvers
{{
    p
    {{
        solver          GAMG;
        smoother        GaussSeidel;
        tolerance       1e-06;
        relTol          0.01;
    }}
    pFinal
    {{
        $p;
        relTol          0;
    }}
    "(U|k|epsilon)(Final)?"
    {{
        solver          smoothSolver;
        smoother        symGaussSeidel;
        tolerance       1e-07;
        relTol          0.1;
    }}
}}

PIMPLE
{{
    nOuterCorrectors 1;
    nCorrectors     {n_correctors};
    nNonOrthogonalCorrectors 0;
}}
"""


def transport_properties(nu_m2s: float) -> str:
    return foam_header("dictionary", "transportProperties", "constant") + (
        f"transportModel  Newtonian;\nnu              {nu_m2s!r};\n")


def turbulence_properties() -> str:
    return foam_header("dictionary", "turbulenceProperties", "constant") + (
        "simulationType  RAS;\nRAS\n{\n    RASModel        kEpsilon;\n    turbulence      on;\n"
        "    printCoeffs     off;\n}\n")
