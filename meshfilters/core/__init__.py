"""Pure numerical algorithms over numpy arrays.  Nothing here imports pymeshlab."""
