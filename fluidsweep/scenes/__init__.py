"""Built-in scenes, shipped with the package (`fluidsweep run NAME`)."""
