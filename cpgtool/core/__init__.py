"""The oscillator itself, free of solvers and files: joint limits, gains, motions (Fourier
series), the conditions of the theorems, initial states and the one symbolic CasADi model of
the right-hand side and outputs, with the errors every layer raises and the small file
primitives (located field parsing, atomic writes, tables) the layers above share. Nothing here
imports from another cpgtool layer."""
