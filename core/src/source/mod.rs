//! Foam sources (METHOD §3–6): the candidate mask (eq. 6), marching squares over it (§4),
//! back-projection of the triangles (eq. 7–8) and emission (eq. 9–10).
