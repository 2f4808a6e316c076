"""Reading what users give cpgtool and writing what it gives back: bounded, typed reading of
input files (schedules, recipes, grids, limits files, URDFs, libraries), the output-path
policy, atomic and sealed writes, and the tables and native-output capture the layers above
share. Above the oscillator's mathematics (``cpgtool.core``, whose errors it raises), below
everything that reads or writes a file."""
