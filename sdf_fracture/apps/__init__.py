"""Apps built on the library: the gallery (``gallery.py``, with its page and
the headless-browser check), and the real-time demo (``realtime.py``).  The
library imports none of them; ``cli.py`` runs them."""
