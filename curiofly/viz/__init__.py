"""Figures from run folders: training curves and visitation heatmaps."""
