"""The FMU model scripts that pythonfmu builds (one class each)."""
