"""Real motion in: a captured clip's window as synthesis reads it (:mod:`.clip`), the sparse
sketch an animator would have drawn of it (:mod:`.sketch_from`), a jump measured as
biomechanics does (:mod:`.measures`) and synthesis set beside the performer (:mod:`.fidelity`)."""
