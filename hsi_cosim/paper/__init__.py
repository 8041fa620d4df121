"""The paper's system: its parameters read once, metrics, figures, storage functional, reference.

``system`` (the blocks of Fig. 2 by role, as model-library objects),
``analysis`` (the metrics of Sec. V and the channels' statistics), ``figures``
(Figs. 3-6), ``storage`` (eqs. (14) and (19)), ``reference`` (the monolithic
delay ODE), ``linear`` (its linearization with Padé delays). Imports the engine
and scenario layers, never studies.
"""
