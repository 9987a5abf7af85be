"""Pure control code of the two seed papers.

numpy/scipy only: no I/O, no clock, no globals, no imports from the rest of ``backend``.
Units are SI everywhere (rad, rad/s, s, m, N, Nm). Equation numbers refer to the paper named:
seed 1 = Mounis, Azlan, Sado, IEEE Access 2020 (FASF-AAN); seed 2 = Zhang, Song, Zhang,
Mech. Sci. 2023 (motion-trend force field). ``shared/spec/controllers.md`` states how each
equation is read.
"""
