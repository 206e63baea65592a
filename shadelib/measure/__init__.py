"""How good and how fast: error metrics and regions, FLIP, SSIM, CIEDE2000, JOD, many images against one
prepared reference, image files, kernel timing, rooflines, the machine's facts. May import scenes, render
and methods; never analysis."""
