"""The walker in MuJoCo: its closed loop on a written run (:mod:`.walker`, the
``closed_loop`` hook of the biped kind) and with the CPG stepping online (:mod:`.online_walker`)."""
