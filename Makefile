# strawcal batch campaigns. Each stage target depends on the previous stage's output
# files, so `make -k campaign` resumes where it stopped (finished runs are reused).
#   make run                       # the main job: BO at quick on the default config (70 runs)
#   make classic                   # the paper's chain: PB -> steepest -> CCD -> surrogates -> verify
#   make campaign CONFIG=my.toml CAMPAIGN=mine FIDELITY=quick JOBS=2
#   make bo CAMPAIGN=mine BO_ARGS="--budget 70 --max-verify 30"   # Bayesian optimisation
#   make standard                  # multi-fidelity calibration quick -> standard (hours)
PYTHON   ?= python3
CONFIG   ?=
CAMPAIGN ?= wheat_straw
FIDELITY ?= quick
JOBS     ?=
EXTRA    ?=
BO_ARGS  ?=
DIR      := runs/$(CAMPAIGN)
ARGS     := $(if $(CONFIG),--config $(CONFIG)) --name $(CAMPAIGN) --fidelity $(FIDELITY) $(if $(JOBS),--jobs $(JOBS)) $(EXTRA)

.PHONY: setup test run classic campaign pb steepest ccd pso-bp verify report bo standard clean-campaign

setup:
	bash .ci/setup

test:
	$(PYTHON) -m ruff check .
	$(PYTHON) -m pytest -q

# the main job: of the two methods within 20 minutes at quick, BO gives the better verdict
# (README, 2026-12-19: BO with 70 runs consistent, 95 % CI 40.10-46.27 deg, n = 19 heaps,
# 17.1-18.1 min; the classic chain rejected, 9.9 min; 2026-12-20, another campaign seed:
# consistent, 95 % CI 40.34-44.99 deg, n = 15 heaps, 14.5 min). Both leave partly standing lumps out.
run: BO_ARGS := --budget 70 --max-verify 30
run: bo

classic: campaign

campaign: $(DIR)/report/report.md

pb: $(DIR)/pb/summary.json
steepest: $(DIR)/steepest/summary.json
ccd: $(DIR)/ccd/summary.json
pso-bp: $(DIR)/pso-bp/summary.json
verify: $(DIR)/verify/summary.json
report: $(DIR)/report/report.md

# an edited CONFIG makes the chain run again (finished runs with unchanged inputs are reused)
$(DIR)/pb/summary.json: $(CONFIG)
	strawcal run-pb $(ARGS)

$(DIR)/steepest/summary.json: $(DIR)/pb/summary.json
	strawcal steepest $(ARGS)

$(DIR)/ccd/summary.json: $(DIR)/steepest/summary.json
	strawcal ccd $(ARGS)

$(DIR)/pso-bp/summary.json: $(DIR)/ccd/summary.json
	strawcal pso-bp $(if $(CONFIG),--config $(CONFIG)) --name $(CAMPAIGN)

# verify exits 3 when the calibration is not verified (consistent or rejected): the summary
# holds the verdict and the chain goes on to the report
$(DIR)/verify/summary.json: $(DIR)/pso-bp/summary.json
	strawcal verify $(ARGS) --from $(DIR)/pso-bp || [ $$? -eq 3 ]

$(DIR)/report/report.md: $(DIR)/verify/summary.json
	strawcal report $(if $(CONFIG),--config $(CONFIG)) --name $(CAMPAIGN)

# BO on PB's significant factors when the campaign has a PB stage, else on the config's
# bo_factors; a search that ends unverified exits with status 3 (its summary holds the
# verdict) and the report is written either way
bo: $(DIR)/bo/summary.json
	strawcal report $(if $(CONFIG),--config $(CONFIG)) --name $(CAMPAIGN)

$(DIR)/bo/summary.json: $(CONFIG)
	strawcal calibrate --method bo $(ARGS) $(BO_ARGS) || [ $$? -eq 3 ]

# multi-fidelity calibration to the paper's scale: co-kriging over quick and standard runs,
# verification at standard with a 95 % CI half-width of at most 2 deg (MF_ARGS: --budget,
# --costs, --ci-half-width, --factors); exits 3 when the goal is not reached (the summary is
# kept). One angle identifies one parameter: G, the one the paper could not measure, with C
# and E at their measured values (section 2.2.4): the member of the C,E,G target set that a
# 3-factor search picks where G alone reaches the target. On 3 factors the first make
# standard spent 125 quick runs without reaching a verification. At standard's seed sd at the
# defaults (3.2 deg, n = 4) a half-width of 2 deg takes about 13 verification runs (494 cost
# units at 38 a run); at G = 0.17 the sd was larger (README), and 700 buys at most 14. A
# resumed campaign must be given the same MF_ARGS (the budget shapes the choices near the end).
# Measured (README, 2026-12-17): with G alone 42.3 deg lies above what standard reaches in
# G <= 0.20 (own fills at 0.20: 37.1 and 41.4 deg; the co-kriging's 95 % band tops out at
# 41.2 deg), so this campaign stops with out_of_range in its summary, naming the bound to
# widen; its report is still written. Widening G does not help (README, 2026-12-18): at
# G = 0.26 three own fills gave a 36.9 deg heap, a partly standing lump and a standing
# column, so G steepens the standard test by making columns stand, not heaps. Nor did
# C = 0.45 (30.3 deg, n = 2), a ten times slower lift (36.1 deg, n = 2), LIGGGHTS' own
# friction limit (tangential_reduce off, 33.4 deg, n = 2), cdt rolling (36.4 deg, n = 2) or straws
# bent by 60 deg (particles.curvature_deg, 34.7 deg, n = 4); Table 5's friction
# corner (B, C, E, F high, A, D low) came closest; G searched from there
#   make standard CONFIG=src/strawcal/configs/table5_corner.toml CAMPAIGN=corner \
#     MF_ARGS="--budget 500 --factors G"
# is rejected at standard, 7-8 deg short of the target (docs/standard_probes.md, "make
# standard from that corner", has the figures).
MF_ARGS ?= --budget 700 --factors G
standard: runs/$(CAMPAIGN)_standard/mfbo/summary.json
	strawcal report $(if $(CONFIG),--config $(CONFIG)) --name $(CAMPAIGN)_standard

runs/$(CAMPAIGN)_standard/mfbo/summary.json: $(CONFIG)
	strawcal calibrate --method mfbo --fidelities quick,standard $(if $(CONFIG),--config $(CONFIG)) \
	  --name $(CAMPAIGN)_standard $(if $(JOBS),--jobs $(JOBS)) $(MF_ARGS) || [ $$? -eq 3 ]

clean-campaign:
	rm -rf $(DIR)
