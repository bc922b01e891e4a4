"""Curiosity modules: ICM (Pathak et al. 2017) and the paper's HCM, behind one interface."""
