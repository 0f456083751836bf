"""The thesis's studies of chapters 3–5, reproduced in one command (``visionsync reproduce``)."""
