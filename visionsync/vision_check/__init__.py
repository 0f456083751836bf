"""``visionsync vision-check``: render workspace poses, measure the markers, score against MuJoCo."""
