"""Files and processes: readers, atomic writes and locks (:mod:`~patopt.io.files`), output
sets with their manifests (:mod:`~patopt.io.outputs`), checkpoints
(:mod:`~patopt.io.checkpoints`) and Ctrl-C handling (:mod:`~patopt.io.interrupt`)."""
