# Set-up, tests and demo. `make test` and `make demo` build everything they need
# on a fresh machine: the Debian packages for off-screen GL and the .venv.
PY      ?= python3.11
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
DEBS    := libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri
export __EGL_VENDOR_LIBRARY_FILENAMES ?= /usr/share/glvnd/egl_vendor.d/50_mesa.json

.PHONY: test demo debs venv figures bench clean

debs:
	@missing=""; for p in $(DEBS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian packages:$$missing"; \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing) || \
	      { echo "error: could not install$$missing; install them by hand (apt-get install$$missing)"; exit 1; }; \
	  else \
	    echo "error: off-screen rendering needs the Debian packages$$missing: run 'sudo apt-get install$$missing'"; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml
	@command -v $(PY) >/dev/null || { echo "error: $(PY) not found (Python 3.11 is required)"; exit 1; }
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	# the CPU wheel first, so that the project's torch requirement is already met
	$(VPY) -m pip install -q torch==2.13.0
	$(VPY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

venv: debs $(STAMP)

test: venv
	$(VPY) -m pytest

demo: venv
	$(VENV)/bin/grefit demo

# the figures are committed: --force replaces them (the scripts keep existing files without it)
figures: venv
	$(VPY) tools/render_stereo_figure.py --force
	$(VPY) tools/make_reconstruction_figure.py --force
	$(VPY) tools/detection_figure.py --force
	$(VPY) tools/pipeline_error_figure.py --force
	$(VPY) tools/arm_figures.py --force
	$(VPY) tools/finger_figures.py --force

bench: venv
	$(VPY) tools/bench_psom.py
	$(VPY) tools/bench_render.py
	$(VPY) tools/bench_posture.py
	$(VPY) tools/bench_pipeline.py

clean:
	rm -rf $(VENV) out .pytest_cache
