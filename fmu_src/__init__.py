"""FMI 2.0 co-simulation FMUs of the MagLev plant, the controllers and the reference, of two kinds
with the same variables: pythonfmu (runtime/, the Python slaves) and native C (native/)."""
