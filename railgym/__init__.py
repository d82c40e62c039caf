"""railgym: wheel-rail re-adhesion control environments with an EKF in the observation pipeline.

Implements the traction system of Moradi & Havangi, "Estimation of Wheel-Rail Adhesion Force Using
Traction System Behavior" (see README): induction motor (alpha, beta), gearbox, wheelset, Polach contact,
changing rail conditions, EKF/UKF estimators, and Gymnasium environments around them.
"""

__version__ = "0.1.0"
