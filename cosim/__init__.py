"""Co-simulation of the AUV loop, and its monolithic reference."""
