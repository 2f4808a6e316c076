"""The walker's controller in the physics loop: feedforward inverse dynamics of the stance
model, balance feedback, the swing foot's task-space correction and the capture point."""
