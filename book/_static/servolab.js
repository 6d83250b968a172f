// servolab book: a static page cannot run a notebook's widgets (they call back into a live
// Python kernel), and the book loads no widget library from outside. Where a notebook
// displayed a widget, say so in one line instead of leaving a blank space.
document.addEventListener("DOMContentLoaded", function () {
  var views = document.querySelectorAll('script[type="application/vnd.jupyter.widget-view+json"]');
  views.forEach(function (view) {
    var note = document.createElement("p");
    note.className = "servolab-widget-note";
    note.textContent =
      "Interactive controls appear here when this notebook runs in Jupyter " +
      "(they call back into a live Python kernel); the output below is drawn with the default values.";
    view.parentNode.insertBefore(note, view);
  });
});
