"""Physical constants, defined once; every model imports them from here.

- ``GRAVITY``: standard acceleration of gravity, 9.80665 m/s^2 (exact by definition,
  3rd CGPM 1901; CODATA).
- ``GAS_CONSTANT_AIR``: specific gas constant of dry air, 287.05287 J/(kg K), the value
  of the ICAO / ISO 2533 standard atmosphere (molar gas constant 8.31432 J/(mol K) over
  the molar mass of air 0.0289644 kg/mol).
"""

GRAVITY = 9.80665  # m/s^2
GAS_CONSTANT_AIR = 287.05287  # J/(kg K)
