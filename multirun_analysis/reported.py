"""Numbers reported in the paper (Table I, 30 Test cases per source task)."""

from __future__ import annotations

from typing import NamedTuple


class ReportedRow(NamedTuple):
    label: str
    successes: dict[str, int]  # task -> successes out of REPORTED_N


REPORTED_N = 30

TABLE1_REPORTED: tuple[ReportedRow, ...] = (
    ReportedRow("Iterative software", {"TurnOffSinkFaucet": 17, "OpenDrawer": 21,
                                       "PickPlaceCounterToSink": 23, "TurnOnMicrowave": 16}),
    ReportedRow("First executable software", {"TurnOffSinkFaucet": 10, "OpenDrawer": 1,
                                              "PickPlaceCounterToSink": 8, "TurnOnMicrowave": 15}),
    ReportedRow("GPT-6 Astra online", {"TurnOffSinkFaucet": 21, "OpenDrawer": 15,
                                       "PickPlaceCounterToSink": 18, "TurnOnMicrowave": 8}),
    ReportedRow("BC-Transformer-10", {"TurnOffSinkFaucet": 7, "OpenDrawer": 2,
                                      "PickPlaceCounterToSink": 1, "TurnOnMicrowave": 1}),
    ReportedRow("GR00T N1.5", {"TurnOffSinkFaucet": 20, "OpenDrawer": 17,
                               "PickPlaceCounterToSink": 27, "TurnOnMicrowave": 11}),
    ReportedRow("pi0.5 / Human300", {"TurnOffSinkFaucet": 15, "OpenDrawer": 24,
                                     "PickPlaceCounterToSink": 25, "TurnOnMicrowave": 6}),
    ReportedRow("pi0 / Human300", {"TurnOffSinkFaucet": 14, "OpenDrawer": 9,
                                   "PickPlaceCounterToSink": 20, "TurnOnMicrowave": 2}),
    ReportedRow("Diffusion Policy / Human300", {"TurnOffSinkFaucet": 8, "OpenDrawer": 4,
                                                "PickPlaceCounterToSink": 9, "TurnOnMicrowave": 3}),
)
