"""The learners: shared parts (competence, motivation, selectors, skills) and the systems."""
