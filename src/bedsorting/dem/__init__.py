"""The numba DEM engine (docs/design.md section 3): LIGGGHTS ``model hertz tangential history``.

Modules, split the way LAMMPS splits a granular run:

- :mod:`.material` -- ``Material``, pair mixing (``Y*``, ``G*``, ``beta_e``), Rayleigh time
- :mod:`.contact` -- the Hertz–Mindlin contact force kernel
- :mod:`.neighbour` -- multi-size cell grids and full Verlet lists with contact history
- :mod:`.integrate` -- velocity Verlet (``nve/sphere``) and the step loop
- :mod:`.walls` -- planar walls
- :mod:`.fluid` -- ``Fluid``: buoyancy and Schiller–Naumann drag in quiescent water
- :mod:`.sleeping` -- ``Sleep``: settled particles stop costing until a neighbour moves
- :mod:`.output` -- LAMMPS dumps, checkpoints, progress bar
- :mod:`.simulation` -- ``Simulation``, the thin object that wires them
- :mod:`.warmup` -- ``warm_up``: every kernel compiled before anything is timed
"""
from .fluid import Fluid
from .material import Material
from .simulation import Contacts, Simulation
from .sleeping import Sleep
from .warmup import warm_up

__all__ = ["Simulation", "Material", "Fluid", "Contacts", "Sleep", "warm_up"]
