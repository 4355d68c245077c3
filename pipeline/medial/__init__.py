"""Medial axis transform (DESIGN §3.3): shrinking ball, Voronoi poles, medial mesh,
regularisation and classification."""
