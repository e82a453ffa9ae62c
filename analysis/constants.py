"""Constants of the paper's protocol and analysis, defined once (no JAX import here).

Both layers read these: ``granular`` (parameters, run pipeline, report) and the
JAX functions of ``analysis``. This module imports nothing, so the engine side
may use it without loading JAX.
"""

#: Initial temperature of the elastic fluid, T**(0) = 1/2 (paper, Sec. II): the
#: melt starts from a lattice with Maxwellian velocities at this temperature,
#: and the Enskog w* = zeta_E* sqrt(2 T(0)) (Eq. 10) uses it.
INITIAL_TEMPERATURE = 0.5

#: The VACF is integrated and fitted only while ln C(s)/C(0) > LOG_CUT (paper,
#: Sec. III: "ln C ~ -4", below which the statistical noise dominates).
LOG_CUT = -4.0

#: Packing fraction phi of the fluid at freezing, by dimension: hard spheres
#: 0.494 (Hoover & Ree, J. Chem. Phys. 49, 3609 (1968): freezing at
#: phi = 0.494, melting at 0.545); hard disks 0.700 (Bernard & Krauth, PRL 107,
#: 155704 (2011): the liquid is stable up to phi = 0.700). Above it the elastic
#: system is not a fluid, and the report says so.
FREEZING_PACKING_FRACTION = {3: 0.494, 2: 0.700}
