"""Code units, defined once.

gpmtree works in dimensionless code units (the paper's tests set c_s = 1, box = 1).  The
conversion to cgs written into snapshot headers (GADGET's UnitLength_in_cm, UnitMass_in_g,
UnitVelocity_in_cm_per_s) is the identity: a length of 1 is 1 cm, and so on.  Magnetic fields,
when MHD arrives, are Gaussian (b^2/8 pi is an energy density).
"""

UNIT_LENGTH_CM = 1.0
UNIT_MASS_G = 1.0
UNIT_VELOCITY_CM_S = 1.0
UNITS = (UNIT_LENGTH_CM, UNIT_MASS_G, UNIT_VELOCITY_CM_S)
