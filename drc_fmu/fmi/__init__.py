"""FMI: the pythonfmu glue, variable tables and the FMU build."""
