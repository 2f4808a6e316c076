"""Gait design for the seven-link biped: the seed, the gait NLP, the acceptance check of a
stored gait, the standing posture, gait-to-gait transitions (NLP and check), a gait family's
nodes by continuation, and the library builder ``biped_gaits`` that puts them together
(``docs/biped_gaits.md``)."""
