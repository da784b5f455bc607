"""The gas and what moves it: gas models, species and mixtures, the gas content law
of a cap on a chamber, flow devices and the waveforms of sources.
"""
