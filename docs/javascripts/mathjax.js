// MathJax 3, served with the site (docs/gen_pages.py copies it from the django-static-mathjax
// package). The guides' maths come as \( \) and \[ \] (pymdownx.arithmatex), the notebooks'
// as $ $ and $$ $$; code and pre blocks are never read as maths.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true,
  },
};
