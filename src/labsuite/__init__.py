"""labsuite: a control-engineering lab in one command.

Twin Rotor MIMO system and Quanser 3-DOF helicopter built from one symbolic source of truth
(CasADi) into real FMI 2.0/3.0 FMUs, co-simulated against LQR/Kalman/LQG and delayed-PI
controllers, with the lab guide's full experiment list, an HTML/PDF report and an autograder.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
