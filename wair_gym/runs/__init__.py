"""What training, evaluation and the commands share below all of them: atomic writes, output
folders and their locks, settings stamps, and the safe policy artefact."""
