"""The monolithic reference: the closed loop of the paper as one ODE, no FMI (the standard the co-simulation is measured against), and the comparison laws."""
