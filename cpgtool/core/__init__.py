"""The oscillator's mathematics, free of solvers and files: joint limits, gains, motions
(Fourier series), the conditions of the theorems, blends and their checks, initial states,
the reference timeline and the one symbolic CasADi model of the right-hand side and outputs,
with the name rule and the errors every layer raises. Nothing here imports another cpgtool
room, nor a file or solver library (h5py, pinocchio, MuJoCo, IPOPT)."""
