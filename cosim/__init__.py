"""Co-simulation of the MagLev FMUs: scenarios, the fmpy master, runs and metrics, the in-process
check without FMUs, the SSP export and the FMI cross-check package."""
