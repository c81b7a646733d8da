"""Controller programs in: a KRL program (the subset vjsim writes, and hand edits within it) read
back into the program the proof replays, against a task's cell (:mod:`.krl`)."""
