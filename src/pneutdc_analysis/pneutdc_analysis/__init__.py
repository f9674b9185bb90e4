"""pneutdc_analysis: offline simulator, stability analysis, bag analysis and reporting.

ROS-free cores: :mod:`~pneutdc_analysis.simulator` (the closed loop of the paper's Fig. 5),
:mod:`~pneutdc_analysis.scenarios`, :mod:`~pneutdc_analysis.stability`,
:mod:`~pneutdc_analysis.spectral` (Eq. 11, 13, 14, 16, 17), :mod:`~pneutdc_analysis.octave`
(Fig. 15), :mod:`~pneutdc_analysis.plots`, :mod:`~pneutdc_analysis.report`. Console script
``pneutdc-sim`` runs the offline reproduction.
"""

__version__ = '0.1.0'
