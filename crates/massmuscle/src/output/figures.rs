//! Figures (SVG and PNG) with plotters and a bundled font.
