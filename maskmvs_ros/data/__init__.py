"""Posed RGB-D data: dataset converters (:mod:`.datasets`) and synthetic sequences (:mod:`.synthetic`)."""
