"""The paper's figures and images, reproduced (DESIGN §8): each module one experiment, declared as
its name, the paper's claim, its specs, the paper's numbers and the paragraph that writes its
verdict (``image1.py`` is the model)."""
