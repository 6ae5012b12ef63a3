"""The robot of models/wip.xml worked out by hand from its geometry, for tests whose expected values
must not come from wipmj's own parameter extraction (docs/model.md gives the formulas).

Body: a 20 kg box of 0.2 x 0.5 x 0.8 m, its CoM L = 0.4 m above the axle. Wheels: uniform 2 kg
discs of radius 0.2 m, 5 cm thick, D = 0.6 m apart, hinge friction B = 0.05 N m s/rad.
"""

M, m, R, D, L, B, G = 20.0, 2.0, 0.2, 0.6, 0.4, 0.05, 9.81
BOX = (0.2, 0.5, 0.8)  # the body's edges along x, y, z [m]


def box_inertia(mass: float = M) -> tuple[float, float, float]:
    """(Ixx, Iyy, Izz) of the body box about its CoM: mass (b^2 + c^2) / 12 about each axis."""
    a, b, c = BOX
    return mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12


JA = m * R**2 / 2  # a disc's spin inertia
JD = m * (3 * R**2 + 0.05**2) / 12  # a disc's inertia about a diameter
IXX, IYY, IZZ = box_inertia()
M22 = M + 2 * m + 2 * JA / R**2  # forward mass
ML = M * L  # forward-tilt coupling
M33 = M * L**2 + IYY  # pitch inertia about the axle
M11_UPRIGHT = IZZ + (m + JA / R**2) * D**2 / 2 + 2 * JD  # yaw inertia, upright
