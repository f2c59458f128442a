"""Native FMUs: the MagLev FMUs in C (FMI 2.0 co-simulation, C99 and libm only).

c/ holds the C runtime (package data): the FMI layer (maglev_fmu.c), the numerics
(maglev_numerics.c) and one source per model (plant, controller, reference). generate.py writes
an FMU's data (value references, start values, controller tables and their anti-windup
projectors, computed at build time) as C and its modelDescription, taken from the pythonfmu
FMU's own so that both kinds describe the same variables; compiler.py builds the binaries
(linux64 with the system C compiler, win64 and darwin64 with Zig); fmu.py packs the FMUs.
"""
