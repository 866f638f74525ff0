"""Files: mesh readers, labels, datasets, atomic writes, verified artefacts, safe names, figures."""
