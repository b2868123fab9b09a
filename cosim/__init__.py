"""Co-simulation: libsumo steps a scenario, the bridge feeds DiPA's featuriser, predictions
are scored online against the futures SUMO realises, and runs export synthetic data."""
