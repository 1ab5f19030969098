"""The coverage agent: control laws §4–7 and feedback linearisation §9 for one robot."""
