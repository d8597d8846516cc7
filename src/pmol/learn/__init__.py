"""Learning a vehicle's setpoint shift from flights: one entry point for every flight.

Learning
    :func:`learn_shift` (:data:`LAWS`): the learner's shift on its route from the flights
    of other vehicles (:class:`pmol.Flight`), as a :class:`pmol.transfer.LearnedShift`
    (:func:`pmol.fly` and :func:`pmol.io.write_shift` take it). Flights that carry their
    vehicle's model (simulated) are learned model-based, by the ``"exact"`` or
    ``"seed"`` law of :mod:`pmol.transfer`; flights without one (real data) go to the
    data-driven learner (``law="auto"``).
"""

from pmol.learn._shift import LAWS, learn_shift

__all__ = ["LAWS", "learn_shift"]
