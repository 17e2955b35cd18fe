"""SUMO coupling: generated ring networks and libsumo runs. Only the CLI layer imports this."""
