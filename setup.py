from glob import glob

from setuptools import find_packages, setup

PACKAGE = "chem_apc"
NODES = [
    "plant_sim_node",
    "mpc_node",
    "setpoint_node",
    "scenario_runner",
    "rto_node",
    "rl_policy_node",
    "pid_node",
    "step_test_node",
    "apc_view_node",
    "opcua_gateway_node",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
        (f"share/{PACKAGE}/config/studies", sorted(glob("config/studies/*.yaml"))),
    ],
    package_data={
        "chem_apc.learning": ["policies/*.pt", "policies/*.json"],
        "chem_apc.view": ["static/*"],
    },
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="chem_apc developers",
    maintainer_email="chem-apc@example.org",
    description="RTO and advanced process control (MPC, NMPC) for chemical plants on ROS 2",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{n} = {PACKAGE}.ros.{n}:main" for n in NODES]
        + [f"chem_apc_study = {PACKAGE}.studies.cli:main"]
        + [f"chem_apc_train = {PACKAGE}.learning.train:main"]
        + [f"chem_apc_bag = {PACKAGE}.bags.cli:main"]
        + [f"chem_apc_ident = {PACKAGE}.identification.cli:main"]
        + [f"chem_apc_virtual_dcs = {PACKAGE}.plant_io.virtual_dcs:main"]
        + [f"chem_apc_certs = {PACKAGE}.plant_io.certs:main"],
    },
)
