"""Other codes: the LAMMPS (GRANULAR) input of a refdem scene, with the parameter mapping."""
