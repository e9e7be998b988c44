"""Launch files of the stack and the plain-data plans they start (:mod:`.plans`)."""
