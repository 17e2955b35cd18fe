<nodes>
    <node id="n0" x="146.319911" y="0.000000" type="priority"/>
    <node id="n1" x="-146.319911" y="0.000000" type="priority"/>
</nodes>
