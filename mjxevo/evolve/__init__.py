"""Evolution + learning: populations, reproduction, learning through the engine, runs and sweeps."""
