"""Control: MPVS controller (5.18)-(5.19), hybrid weight scheduler (5.12)-(5.17), supervisor."""
