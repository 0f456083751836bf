"""Config texts shared by the command-line tests (a short single-arm task that runs in ~0.1 s)."""

SHORT_TASK = """
name = "short"
scene = "single_arm"
duration = 0.2

[[arms]]
name = "arm"

[arms.trajectory]
kind = "cubic"
start = [0.594, 0.078]
end = [0.246, 0.472]
t_f = 10.0
"""
